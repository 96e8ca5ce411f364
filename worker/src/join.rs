//! `oga-worker join`: claim tasks from a server, run the engine, heartbeat with checkpoints,
//! deliver results; on SIGTERM checkpoint and release the lease; reconnect with backoff.
//!
//! One task at a time per process, using all its threads for the combinations. The loop is a
//! thin wrapper around [`execute`], which runs one lease to its end.

use crate::eta::{Event, Stage, TaskClock};
use crate::job::{self, Concluded, Prepared, Replays, Timing};
use crate::spool::{Delivery, Message, Spool};
use crate::WorkerError;
use oga_api::client::{Client, ClientError};
use oga_api::spec::JobSpec;
use oga_api::wire::{
    ClaimRequest, Complete, Fail, Heartbeat, Lease, Release, TaskKind, VerifyArtifact,
    MAX_REMAINING_S, WORKER_PROTOCOL,
};
use oga_engine::calibrate::Descent;
use oga_engine::heldout;
use oga_engine::robustness::{reference_on_models, ReferenceOnModels};
use oga_engine::search::segment_task_result;
use oga_engine::search::HandOverCheckpoint;
use oga_engine::search::{evaluator_for, Checkpoint, SegmentResult, SegmentRun};
use oga_engine::search::{member_prepass, prepass_steps};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Options of `join`.
#[derive(Clone, Debug)]
pub struct JoinOptions {
    pub server: String,
    pub token: Option<String>,
    pub name: String,
    pub host: String,
    /// Idle poll period when there is no work.
    pub poll: Duration,
    /// Where finished results wait until the server answers them (see [`crate::spool`]).
    pub spool: PathBuf,
}

/// How a lease ended on this side.
#[derive(Debug, PartialEq)]
pub enum LeaseEnd {
    /// The result was delivered.
    Completed,
    /// Shutting down: the checkpoint was handed back with the lease.
    Released,
    /// The job was cancelled; the task was dropped.
    Cancelled,
    /// The lease was no longer current (409): the work was dropped.
    Lost,
    /// The task failed and the failure was reported.
    Failed(String),
}

/// Where a worker's time went: its own accounting of compute against the protocol, printed
/// when it stops (`bench/overhead.sh` reads it).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Accounting {
    /// Leases run to their end.
    pub tasks: u64,
    /// Engine work (the task itself), s.
    pub compute_s: f64,
    /// Claims answered with a task, s.
    pub claim_s: f64,
    /// Artefact downloads, s.
    pub fetch_s: f64,
    /// Delivering results (complete, release, fail), s.
    pub deliver_s: f64,
    /// Heartbeat requests, s; they run beside the compute, on their own thread.
    pub heartbeat_s: f64,
    /// Waiting with nothing to do: claims answered with nothing, poll periods, backoff, s.
    pub idle_s: f64,
}

impl Accounting {
    /// Time outside compute on the compute thread (claims, downloads, deliveries) per second of
    /// compute.
    pub fn protocol_share(&self) -> f64 {
        (self.claim_s + self.fetch_s + self.deliver_s) / self.compute_s.max(1e-9)
    }
}

/// Artefacts by hash, the last prepared job, and the calibration of the last job whose
/// descents this worker ran.
#[derive(Default)]
pub struct Cache {
    artifacts: HashMap<String, String>,
    prepared: Option<(String, Arc<Prepared>)>,
    /// By spec hash: kept while this worker runs calibrate tasks of the job, dropped at its
    /// first task of another kind (the job's prepare task follows its last descent, and the
    /// responses are hundreds of MB on a long part), replaced by another job's calibration, and
    /// not kept for a cancelled job.
    calibrating: Option<(String, job::Calibrating)>,
    /// Time spent downloading artefacts, s.
    fetch_s: f64,
    /// How long a download is sent again while the server cannot be reached: the current
    /// lease's length ([`lease_length`]).
    patience: Duration,
}

/// A lease's length: the server asks for four heartbeats per lease.
fn lease_length(lease: &Lease) -> Duration {
    Duration::from_millis(lease.heartbeat_ms.max(0) as u64 * 4)
}

/// `GET /v1/artifacts/{hash}`, sent again with backoff (100 ms doubling to 2 s) while the server
/// cannot be reached, for up to `patience`: a server restarted within a lease then fails no
/// task whose download it interrupted. An answer, even a refusal, is returned at once.
fn fetch_patiently(client: &Client, hash: &str, patience: Duration) -> Result<String, ClientError> {
    let deadline = Instant::now() + patience;
    let mut pause = Duration::from_millis(100);
    loop {
        match client.artifact(hash) {
            Err(ClientError::Transport(_)) if Instant::now() + pause < deadline => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_secs(2));
            }
            answered => return answered,
        }
    }
}

impl Cache {
    fn artifact(&mut self, client: &Client, hash: &str) -> Result<String, ClientError> {
        if let Some(a) = self.artifacts.get(hash) {
            return Ok(a.clone());
        }
        let t = Instant::now();
        let text = fetch_patiently(client, hash, self.patience);
        self.fetch_s += t.elapsed().as_secs_f64();
        let text = text?;
        if self.artifacts.len() > 64 {
            self.artifacts.clear();
        }
        self.artifacts.insert(hash.to_string(), text.clone());
        Ok(text)
    }

    fn spec(&mut self, client: &Client, hash: &str) -> Result<JobSpec, TaskError> {
        let text = self.artifact(client, hash)?;
        Ok(JobSpec::from_json(&text)?)
    }

    /// The calibration of the job of `spec_hash`, taken out of the cache (so a descent that
    /// fails or panics leaves none behind); [`Cache::keep_calibrating`] puts it back.
    fn take_calibrating(
        &mut self,
        client: &Client,
        spec_hash: &str,
    ) -> Result<job::Calibrating, TaskError> {
        if let Some((hash, c)) = self.calibrating.take() {
            if hash == spec_hash {
                return Ok(c);
            }
        }
        let spec = self.spec(client, spec_hash)?;
        let profile = spec.validate()?;
        Ok(job::Calibrating::new(&spec, profile)?)
    }

    fn keep_calibrating(&mut self, spec_hash: &str, calibrating: job::Calibrating) {
        self.calibrating = Some((spec_hash.to_string(), calibrating));
    }

    fn prepared(&mut self, client: &Client, lease: &Lease) -> Result<Arc<Prepared>, TaskError> {
        let hash = lease.prepared_hash.clone().ok_or(TaskError::Fatal(
            "the lease names no prepared artefact".into(),
        ))?;
        // Keyed by the spec too: two jobs may share a prepared artefact (the same part and
        // K*) but not the options, tool or program notes the spec adds.
        let key = format!("{}/{hash}", lease.spec_hash);
        if let Some((k, p)) = &self.prepared {
            if *k == key {
                return Ok(p.clone());
            }
        }
        let spec = self.spec(client, &lease.spec_hash)?;
        let profile = spec.validate()?;
        let artifact = serde_json::from_str(&self.artifact(client, &hash)?)
            .map_err(|e| TaskError::Fatal(e.to_string()))?;
        let prepared = Arc::new(
            Prepared::from_artifact(&spec, profile, artifact)
                .map_err(|e| TaskError::Fatal(e.to_string()))?,
        );
        self.prepared = Some((key, prepared.clone()));
        Ok(prepared)
    }
}

/// Why a task did not produce a result.
#[derive(Debug, thiserror::Error)]
enum TaskError {
    /// The server could not be reached: retry later.
    #[error("{0}")]
    Transport(#[from] ClientError),
    /// The job itself is at fault: retrying will not help.
    #[error("{0}")]
    Fatal(String),
}

impl From<oga_engine::error::FieldError> for TaskError {
    fn from(e: oga_engine::error::FieldError) -> Self {
        TaskError::Fatal(e.to_string())
    }
}

impl From<WorkerError> for TaskError {
    fn from(e: WorkerError) -> Self {
        TaskError::Fatal(e.to_string())
    }
}

/// What the heartbeat thread and the compute loop share.
#[derive(Default)]
struct Shared {
    /// Heartbeat request time, µs.
    heartbeat_us: AtomicU64,
    steps_done: AtomicU64,
    steps_total: AtomicU64,
    /// The task's stages and how far it got, for the remaining time its heartbeats report;
    /// `None` for a task that reports none: a calibration descent and the prepare task, and the
    /// search phase's segments (the server's ETA counts their steps) and reference task.
    clock: Mutex<Option<TaskClock>>,
    checkpoint: Mutex<Option<String>>,
    cancel: AtomicBool,
    lost: AtomicBool,
    finished: AtomicBool,
}

impl Shared {
    /// Starts the clock of a task of `stages` on a worker where one pass takes `pass_s`.
    fn start_clock(&self, pass_s: f64, stages: Vec<Stage>) {
        *self.clock.lock().expect("no panics while holding") =
            Some(TaskClock::new(pass_s, stages, Instant::now()));
    }

    /// Tells the task's clock (if it has one) `event`.
    fn tell(&self, event: Event) {
        if let Some(clock) = self.clock.lock().expect("no panics while holding").as_mut() {
            clock.on(event, Instant::now());
        }
    }

    /// One pass on this worker for the task's clock (`TaskClock::pass_s`); `None` without one.
    fn pass_s(&self) -> Option<f64> {
        let clock = self.clock.lock().expect("no panics while holding");
        clock.as_ref().map(TaskClock::pass_s)
    }

    /// What the task's estimate rests on now (`TaskClock::basis`); `None` without a clock.
    fn basis(&self) -> Option<(usize, bool)> {
        let clock = self.clock.lock().expect("no panics while holding");
        clock.as_ref().map(TaskClock::basis)
    }

    /// The task's remaining seconds now, when its clock has an estimate.
    fn remaining_s(&self) -> Option<f64> {
        let clock = self.clock.lock().expect("no panics while holding");
        let remaining = clock.as_ref()?.remaining_s(Instant::now())?;
        remaining
            .is_finite()
            .then_some(remaining.min(MAX_REMAINING_S))
    }
}

/// What the compute part returned.
enum Computed {
    Result(String),
    Stopped(Option<String>),
    Dropped,
}

/// Claims and runs tasks until `stop` is set; returns the worker's accounting.
pub fn join(options: &JoinOptions, stop: &AtomicBool) -> Result<Accounting, WorkerError> {
    let client = Client::new(&options.server, options.token.clone());
    let spool = Spool::open(&options.spool).map_err(|e| WorkerError::File {
        path: options.spool.display().to_string(),
        message: e.to_string(),
    })?;
    let mut cache = Cache::default();
    let mut account = Accounting::default();
    let mut backoff = Duration::from_millis(200);
    // A claim keeps its key until it is answered, so a claim whose answer was lost (the server
    // granted a lease and died, say) is answered with that lease when it is sent again.
    let new_claim = || ClaimRequest {
        worker: options.name.clone(),
        host: options.host.clone(),
        protocol: WORKER_PROTOCOL,
        claim_key: Some(uuid::Uuid::new_v4().simple().to_string()),
    };
    let mut claim = new_claim();
    while !stop.load(Ordering::SeqCst) {
        // What an earlier run (or an outage) left undelivered goes first.
        for (path, d) in spool.pending() {
            match d.send(&client, Duration::ZERO, stop) {
                Err(e) if e.status().is_none_or(|s| s >= 500) => {}
                answered => {
                    eprintln!(
                        "oga-worker {}: spooled delivery of task {}: {}",
                        options.name,
                        d.task_id,
                        answered.map_or_else(|e| e.to_string(), |_| "accepted".into())
                    );
                    spool.forget(&path);
                }
            }
        }
        let idle = Instant::now();
        let claimed = client.claim(&claim);
        if claimed.is_ok() {
            claim = new_claim();
        }
        match claimed {
            Ok(Some(lease)) => {
                account.claim_s += idle.elapsed().as_secs_f64();
                backoff = Duration::from_millis(200);
                let outcome = execute_accounted(
                    &client,
                    &lease,
                    stop,
                    &mut cache,
                    &mut account,
                    Some(&spool),
                );
                eprintln!(
                    "oga-worker {}: {} task {} (job {}, attempt {}): {:?}",
                    options.name,
                    lease.kind.as_str(),
                    lease.task_id,
                    lease.job_id,
                    lease.attempt,
                    outcome
                );
            }
            Ok(None) => {
                sleep_unless(stop, options.poll);
                account.idle_s += idle.elapsed().as_secs_f64();
            }
            // A refusal no retry can change (a bad token, or a claim the server does not take:
            // another protocol, a name or host it refuses): the worker stops with the server's
            // reason. Other 4xx (a proxy's 404 during a deploy) are retried.
            Err(e) if matches!(e.status(), Some(401 | 403 | 422)) => {
                return Err(WorkerError::File {
                    path: options.server.clone(),
                    message: format!("the server refuses this worker's claims: {e}"),
                });
            }
            Err(e) => {
                eprintln!(
                    "oga-worker {}: no answer to the claim ({e}); retrying in {:.1} s",
                    options.name,
                    backoff.as_secs_f64()
                );
                sleep_unless(stop, backoff);
                account.idle_s += idle.elapsed().as_secs_f64();
                backoff = (backoff * 2).min(Duration::from_secs(10));
            }
        }
    }
    Ok(account)
}

fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let until = Instant::now() + d;
    while Instant::now() < until && !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(20).min(d));
    }
}

/// Runs one lease to its end: computes with a heartbeat thread beside, then completes,
/// releases or fails it.
pub fn execute(client: &Client, lease: &Lease, stop: &AtomicBool, cache: &mut Cache) -> LeaseEnd {
    execute_accounted(client, lease, stop, cache, &mut Accounting::default(), None)
}

/// The result a lease's task computes, without delivering it (for tests that play a worker
/// which tampers with what it computed); `Err` with the task's error.
pub fn compute_result(client: &Client, lease: &Lease, cache: &mut Cache) -> Result<String, String> {
    let (stop, shared) = (AtomicBool::new(false), Shared::default());
    match crate::on_pool(|| compute(client, lease, &stop, &shared, cache)) {
        Ok(Computed::Result(result)) => Ok(result),
        Ok(Computed::Stopped(_) | Computed::Dropped) => Err("the task stopped".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// [`execute`], adding where the time went to `account`.
fn execute_accounted(
    client: &Client,
    lease: &Lease,
    stop: &AtomicBool,
    cache: &mut Cache,
    account: &mut Accounting,
    spool: Option<&Spool>,
) -> LeaseEnd {
    let shared = Arc::new(Shared::default());
    let beat = {
        let (client, lease, shared) = (client.clone(), lease.clone(), shared.clone());
        std::thread::spawn(move || heartbeats(&client, &lease, &shared))
    };
    let (t, fetched) = (Instant::now(), cache.fetch_s);
    cache.patience = lease_length(lease);
    let computed = crate::on_pool(|| {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            compute(client, lease, stop, &shared, cache)
        }))
        .unwrap_or_else(|panic| {
            let cause = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("a panic");
            Err(TaskError::Fatal(format!("the computation failed: {cause}")))
        })
    });
    let fetch = cache.fetch_s - fetched;
    let compute_s = t.elapsed().as_secs_f64() - fetch;
    account.fetch_s += fetch;
    account.compute_s += compute_s;
    account.tasks += 1;
    shared.finished.store(true, Ordering::SeqCst);
    let _ = beat.join();
    account.heartbeat_s += shared.heartbeat_us.load(Ordering::SeqCst) as f64 * 1e-6;
    let t = Instant::now();
    let outcome = deliver(client, lease, &shared, computed, spool, stop);
    let deliver_s = t.elapsed().as_secs_f64();
    account.deliver_s += deliver_s;
    // In passes too where the task has a clock: what its delivery stage is foreseen in
    // (`eta::DELIVERY_PASSES` for a verify task).
    let in_passes = shared
        .pass_s()
        .filter(|&p| p > 0.0)
        .map_or(String::new(), |p| {
            format!(" ({:.1} passes of {p:.2} s)", deliver_s / p)
        });
    eprintln!(
        "oga-worker: task {} ({}) fetched in {fetch:.1} s, computed in {compute_s:.1} s, delivered in {deliver_s:.1} s{in_passes}",
        lease.task_id,
        lease.kind.as_str()
    );
    outcome
}

/// Completes, releases or fails a lease with what the compute gave: kept in the spool, then
/// sent until the server answers, for up to two lease lengths (a few seconds when stopping).
fn deliver(
    client: &Client,
    lease: &Lease,
    shared: &Shared,
    computed: Result<Computed, TaskError>,
    spool: Option<&Spool>,
    stop: &AtomicBool,
) -> LeaseEnd {
    if shared.lost.load(Ordering::SeqCst) {
        return LeaseEnd::Lost;
    }
    if shared.cancel.load(Ordering::SeqCst) {
        return LeaseEnd::Cancelled;
    }
    let attempt = lease.attempt;
    let (message, done) = match computed {
        Ok(Computed::Result(result)) => (
            Message::Complete(Complete { attempt, result }),
            LeaseEnd::Completed,
        ),
        Ok(Computed::Stopped(checkpoint)) => (
            Message::Release(Release {
                attempt,
                checkpoint,
            }),
            LeaseEnd::Released,
        ),
        Ok(Computed::Dropped) => return LeaseEnd::Cancelled,
        Err(e) => {
            let retryable = matches!(e, TaskError::Transport(_));
            let error = e.to_string();
            (
                Message::Fail(Fail {
                    attempt,
                    error: error.clone(),
                    retryable,
                }),
                LeaseEnd::Failed(error),
            )
        }
    };
    let delivery = Delivery {
        task_id: lease.task_id,
        token: lease.token.clone(),
        message,
    };
    // A full disk must not stop the delivery itself.
    let kept = spool.and_then(|s| s.keep(&delivery).ok());
    let patience = if stop.load(Ordering::SeqCst) {
        Duration::from_secs(5)
    } else {
        Duration::from_millis((8 * lease.heartbeat_ms).max(2_000) as u64)
    };
    let sent = delivery.send(client, patience, stop);
    let answered = !matches!(&sent, Err(e) if e.status().is_none_or(|s| s >= 500));
    if let (true, Some(path), Some(spool)) = (answered, &kept, spool) {
        spool.forget(path);
    }
    match sent {
        Ok(()) => done,
        Err(e) if e.status() == Some(409) => LeaseEnd::Lost,
        Err(e) if answered && matches!(delivery.message, Message::Complete(_)) => {
            // The server refused the result (it does not fit the task): the same computation
            // would give it again, so the task fails with the server's reason at once instead of
            // waiting, leased, for its lease to expire.
            let error = format!("the server refused the result: {e}");
            let fail = Delivery {
                task_id: lease.task_id,
                token: lease.token.clone(),
                message: Message::Fail(Fail {
                    attempt,
                    error: error.clone(),
                    retryable: false,
                }),
            };
            if let Err(e) = fail.send(client, patience, stop) {
                eprintln!("oga-worker: could not report the refused result as a failure: {e}");
            }
            LeaseEnd::Failed(error)
        }
        Err(e) if answered => LeaseEnd::Failed(format!("the server refused the delivery: {e}")),
        Err(e) => LeaseEnd::Failed(format!(
            "could not reach the server ({e}); the delivery waits in the spool"
        )),
    }
}

/// How soon a task's estimate of its remaining time goes out once it rests on something new (its
/// first estimate, a new stage, a stage's first measured rate; `TaskClock::basis`), instead of
/// a whole heartbeat period later: a phase shows no ETA until every task in it has reported, and
/// a prior it has outgrown for up to a period (15 s with `bench/served.py`'s leases: the whole
/// impeller's verify phase showed 57 s left for its first 15 s, where 98 s were).
const NEW_ESTIMATE_AFTER: Duration = Duration::from_secs(1);

fn heartbeats(client: &Client, lease: &Lease, shared: &Shared) {
    let period = Duration::from_millis(lease.heartbeat_ms.max(50) as u64);
    let mut last = Instant::now();
    let mut sent_basis = None;
    while !shared.finished.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(20));
        let since = last.elapsed();
        let basis = shared.basis();
        let new_estimate =
            since >= NEW_ESTIMATE_AFTER && basis != sent_basis && shared.remaining_s().is_some();
        if since < period && !new_estimate {
            continue;
        }
        last = Instant::now();
        let body = Heartbeat {
            attempt: lease.attempt,
            steps_done: shared.steps_done.load(Ordering::SeqCst),
            steps_total: shared.steps_total.load(Ordering::SeqCst),
            remaining_s: shared.remaining_s(),
            checkpoint: shared
                .checkpoint
                .lock()
                .expect("no panics while holding")
                .take(),
        };
        if body.remaining_s.is_some() {
            sent_basis = basis;
        }
        let t = Instant::now();
        let reply = client.heartbeat(&lease.token, &body);
        shared
            .heartbeat_us
            .fetch_add(t.elapsed().as_micros() as u64, Ordering::SeqCst);
        match reply {
            Ok(reply) if reply.cancel => {
                shared.cancel.store(true, Ordering::SeqCst);
                return;
            }
            Ok(_) => {}
            Err(e) if e.status() == Some(409) => {
                shared.lost.store(true, Ordering::SeqCst);
                return;
            }
            Err(e @ ClientError::Problem { .. }) => {
                eprintln!("oga-worker: heartbeat refused: {e}");
            }
            // Keep computing while the server is away; the lease may survive the gap.
            Err(_) => {}
        }
    }
}

/// Whether the compute loop should stop now.
fn interrupted(shared: &Shared) -> bool {
    shared.cancel.load(Ordering::SeqCst) || shared.lost.load(Ordering::SeqCst)
}

fn compute(
    client: &Client,
    lease: &Lease,
    stop: &AtomicBool,
    shared: &Shared,
    cache: &mut Cache,
) -> Result<Computed, TaskError> {
    if lease.kind != TaskKind::Calibrate {
        cache.calibrating = None;
    }
    match lease.kind {
        TaskKind::Calibrate => {
            // Not checkpointed: a descent on the windows takes seconds to a minute, so an
            // interrupted one is run again from its start (the responses it simulated stay).
            let start = lease.calibration_start.ok_or(TaskError::Fatal(
                "a calibrate lease without its start".into(),
            ))?;
            let calibrating = cache.take_calibrating(client, &lease.spec_hash)?;
            let before = calibrating.simulated();
            let descent = calibrating.descent(start);
            let made = calibrating.simulated() - before;
            eprintln!(
                "oga-worker: calibrate task {} (descent {start}) simulated {made} of the {} \
                 responses it scored on ({} kept from this job's earlier descents on this worker)",
                lease.task_id,
                descent.simulations,
                descent.simulations - made
            );
            // Kept after a lost lease (the descent may come back here), not for a cancelled job.
            if !shared.cancel.load(Ordering::SeqCst) {
                cache.keep_calibrating(&lease.spec_hash, calibrating);
            }
            if interrupted(shared) {
                return Ok(Computed::Dropped);
            }
            Ok(Computed::Result(
                serde_json::to_string(&descent).expect("descents serialise"),
            ))
        }
        TaskKind::Prepare => {
            let spec = cache.spec(client, &lease.spec_hash)?;
            let profile = spec.validate()?;
            // A job that calibrated in calibrate tasks: their descents, in start order.
            let descents = match lease.calibration_results.as_slice() {
                [] => None,
                hashes => Some(
                    hashes
                        .iter()
                        .map(|h| {
                            serde_json::from_str::<Descent>(&cache.artifact(client, h)?)
                                .map_err(|e| TaskError::Fatal(format!("descent {h}: {e}")))
                        })
                        .collect::<Result<Vec<_>, TaskError>>()?,
                ),
            };
            let prepared = job::prepare_base(&spec, profile, descents)?;
            Ok(Computed::Result(
                serde_json::to_string(&prepared.artifact()).expect("artefacts serialise"),
            ))
        }
        TaskKind::Prepass => {
            // Not checkpointed: a pre-pass is a few searches of the first cutting run, so an
            // interrupted one is run again from its start. Its heartbeats carry no progress (the
            // number of runs is known only at the end); the job's progress counts segments.
            let prepared = cache.prepared(client, lease)?;
            // An upper bound: a run that ends where it started stops the pre-pass early.
            let total = prepass_steps(&prepared.machine, &prepared.problem, lease.member);
            shared.start_clock(prepared.pass_s, vec![Stage::stepped(None)]);
            let mut done = 0;
            let outcome = member_prepass(
                &prepared.machine,
                &prepared.problem,
                lease.member,
                &mut || {
                    done += 1;
                    shared.tell(Event::Steps(done.min(total), total));
                },
            );
            if interrupted(shared) {
                return Ok(Computed::Dropped);
            }
            Ok(Computed::Result(
                serde_json::to_string(&outcome).expect("outcomes serialise"),
            ))
        }
        TaskKind::Reference => {
            let prepared = cache.prepared(client, lease)?;
            let reference = reference_on_models(&prepared.machine, prepared.reference_gains);
            Ok(Computed::Result(
                serde_json::to_string(&reference).expect("results serialise"),
            ))
        }
        TaskKind::Segment => {
            let prepared = cache.prepared(client, lease)?;
            let segment = lease.segment.ok_or(TaskError::Fatal(
                "a segment lease without its segment".into(),
            ))?;
            // The search this segment task is (one of a portfolio's, or the job's own).
            let problem = prepared.problem.member(segment.member);
            let mut run = match &lease.checkpoint_hash {
                Some(h) => {
                    let checkpoint = Checkpoint::from_json(&cache.artifact(client, h)?)?;
                    if checkpoint.segment != segment {
                        return Err(TaskError::Fatal(
                            "the checkpoint belongs to another segment".into(),
                        ));
                    }
                    let run = SegmentRun::resume(&prepared.machine, &problem, checkpoint)?;
                    eprintln!(
                        "oga-worker: resuming segment task {} from its checkpoint at step {}",
                        lease.task_id,
                        run.progress().0
                    );
                    run
                }
                None => SegmentRun::start(&prepared.machine, &problem, segment),
            };
            let mut evaluator = evaluator_for(&problem);
            let stopped = drive(
                lease,
                stop,
                shared,
                &mut run,
                |run| run.step(evaluator.as_mut()).is_some(),
                |run| run.progress(),
                |run| run.checkpoint().to_json(),
            );
            Ok(stopped.unwrap_or_else(|| {
                let result =
                    segment_task_result(&prepared.machine, &prepared.problem, run.finish());
                Computed::Result(serde_json::to_string(&result).expect("results serialise"))
            }))
        }
        TaskKind::Robustness => {
            // Not checkpointed: the hand-over is a replay of the true run and the seam searches
            // (about 70 s of the whole impeller), so an interrupted one runs again from its start.
            let prepared = cache.prepared(client, lease)?;
            let results = segment_results(client, lease, cache)?;
            let hand_over = job::hand_over_stage(&prepared, &results);
            shared.start_clock(prepared.pass_s, job::robustness_stages(hand_over));
            let share = job::robustness_share(&prepared, results, &mut |e| shared.tell(e))?;
            if interrupted(shared) {
                return Ok(Computed::Dropped);
            }
            Ok(Computed::Result(
                serde_json::to_string(&share).expect("results serialise"),
            ))
        }
        TaskKind::Verify => {
            let spec = cache.spec(client, &lease.spec_hash)?;
            let prepared = cache.prepared(client, lease)?;
            let results = segment_results(client, lease, cache)?;
            let checkpoint = match &lease.checkpoint_hash {
                Some(h) => Some(HandOverCheckpoint::from_json(&cache.artifact(client, h)?)?),
                None => None,
            };
            // A job that was past its prepare task when the server gained reference tasks has
            // none, and one stored before they replayed the held-out models has no REF there:
            // the verify task computes what is missing (the same pure functions, the same bits).
            let mut reference: ReferenceOnModels = match &lease.reference_result {
                Some(h) => serde_json::from_str(&cache.artifact(client, h)?)
                    .map_err(|e| TaskError::Fatal(e.to_string()))?,
                None => reference_on_models(&prepared.machine, prepared.reference_gains),
            };
            if reference.held_out_um.is_empty() {
                reference.held_out_um =
                    heldout::reference_means(&prepared.machine, prepared.reference_gains);
            }
            let replays = if lease.robustness_task {
                Replays::VerifyShare(&reference)
            } else {
                Replays::All(&reference)
            };
            let hand_over = job::hand_over_stage(&prepared, &results);
            shared.start_clock(prepared.pass_s, job::verify_stages(hand_over, replays));
            let t = Instant::now();
            let approximation = job::approximation(&prepared);
            let approximation_s = t.elapsed().as_secs_f64();
            shared.tell(Event::StageDone);
            let t0 = Instant::now();
            let resuming = checkpoint.is_some();
            let (results, seams, portfolio) = {
                let (mut h, portfolio) = job::hand_over(&prepared, results, checkpoint)?;
                if resuming {
                    let (done, total) = h.progress();
                    eprintln!(
                        "oga-worker: resuming verify task {} from its checkpoint at {done} of \
                         {total} (seam-search steps where it searches, else samples)",
                        lease.task_id,
                    );
                }
                if let Some(stopped) = drive(
                    lease,
                    stop,
                    shared,
                    &mut h,
                    |h| h.step().is_some(),
                    |h| h.progress(),
                    |h| h.checkpoint().to_json(),
                ) {
                    return Ok(stopped);
                }
                shared.tell(Event::StageDone);
                let (results, seams) = h.finish();
                (results, seams, portfolio)
            };
            // Wall times of the earlier tasks are the server's to report.
            let timing = Timing {
                seams_s: t0.elapsed().as_secs_f64(),
                ..Timing::default()
            };
            let parts = Concluded {
                results,
                seams,
                portfolio,
                approximation,
                approximation_s,
            };
            let outcome = job::conclude(&spec, prepared, parts, replays, timing, &mut |e| {
                shared.tell(e)
            })?;
            let artifact = VerifyArtifact {
                report: outcome.report.clone(),
                schedule: job::schedule_doc(&outcome.prepared.machine, &outcome.schedule),
                plots: None,
                on_models: outcome.on_models.clone(),
                held_out_part: outcome.held_out_part.clone(),
            };
            Ok(Computed::Result(
                serde_json::to_string(&artifact).expect("artefacts serialise"),
            ))
        }
    }
}

/// The results of the lease's segments, in segment order (verify and robustness tasks).
fn segment_results(
    client: &Client,
    lease: &Lease,
    cache: &mut Cache,
) -> Result<Vec<SegmentResult>, TaskError> {
    let mut results = Vec::with_capacity(lease.segment_results.len());
    for h in &lease.segment_results {
        let r: SegmentResult = serde_json::from_str(&cache.artifact(client, h)?)
            .map_err(|e| TaskError::Fatal(e.to_string()))?;
        results.push(r);
    }
    Ok(results)
}

/// Steps a resumable computation until `step` says it is done, publishing its progress and (every
/// half heartbeat) its checkpoint for the heartbeat thread. Returns what to do instead of a
/// result when the worker stops (checkpoint and release), or the job is cancelled or the lease
/// lost (drop).
fn drive<T>(
    lease: &Lease,
    stop: &AtomicBool,
    shared: &Shared,
    work: &mut T,
    mut step: impl FnMut(&mut T) -> bool,
    progress: impl Fn(&T) -> (usize, usize),
    checkpoint: impl Fn(&T) -> String,
) -> Option<Computed> {
    let every = Duration::from_millis((lease.heartbeat_ms / 2).max(20) as u64);
    let mut published = Instant::now();
    loop {
        let (done, total) = progress(work);
        shared.steps_done.store(done as u64, Ordering::SeqCst);
        shared.steps_total.store(total as u64, Ordering::SeqCst);
        shared.tell(Event::Steps(done, total));
        if stop.load(Ordering::SeqCst) {
            return Some(Computed::Stopped(Some(checkpoint(work))));
        }
        if interrupted(shared) {
            return Some(Computed::Dropped);
        }
        if published.elapsed() >= every {
            *shared.checkpoint.lock().expect("no panics while holding") = Some(checkpoint(work));
            published = Instant::now();
        }
        if !step(work) {
            return None;
        }
    }
}

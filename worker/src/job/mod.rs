//! A job's phases: calibrate (the descents of `K*`) → prepare (plan, `K*`, REF) → segments →
//! verify, as the server's `calibrate`, `prepare`, `prepass`, `segment`, `reference`, `verify`
//! and `robustness` tasks, and
//! [`run_job`], which runs them all in one process, the segments side by side on rayon.
//!
//! - [`report`]: engine results → the api's [`Report`](oga_api::report::Report) and schedule
//!   document, pure.
//! - [`outputs`]: the files `oga-worker run` writes besides the report.

mod outputs;
mod report;

pub use outputs::Outputs;
pub use report::{schedule_doc, DENSE_POINTS_PER_SAMPLE};

use crate::eta::{
    Event, Stage, DELIVERY_PASSES, DENSE_PASSES, HAND_OVER_PRIOR_PASSES, HELD_OUT_PASSES,
    VERIFY_PASSES,
};
use crate::offline::{build_machine, Provenance};
use crate::WorkerError;
use oga_api::report::Report;
use oga_api::spec::JobSpec;
use oga_api::wire::{PreparedArtifact, RobustnessShare};
use oga_engine::activity::schedule_activity;
use oga_engine::axis::Gains;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::calibrate::{
    calibrate, calibrate_gains, calibration, calibration_descents, join_descents, Calibration,
    Descent, Descents,
};
use oga_engine::error::FieldError;
use oga_engine::heldout::{
    held_out, held_out_part, schedule_on_held_out, variants, HeldOutPart, TASK_HELD_OUT_FROM,
};
use oga_engine::plan::PlanSummary;
use oga_engine::profile::MachineProfile;
use oga_engine::program::Notes;
use oga_engine::robustness::{
    assess, cases, reference_on_models, schedule_on_models, ReferenceOnModels, ScheduleOnModels,
    TASK_MODELS,
};
use oga_engine::search::Member;
use oga_engine::search::{approximation_window, measure_approximation, ApproximationCheck};
use oga_engine::search::{combinations_over_limit, MAX_COMBINATIONS};
use oga_engine::search::{combine_prepasses, member_prepass, prepass_searches, PrepassOutcome};
use oga_engine::search::{
    evaluator_for, hand_over_searches, plan_segments, stitch, verify, Case, HandOver,
    HandOverCheckpoint, Problem, Restart, Schedule, SeamRepair, SegmentResult, SegmentRun,
    SegmentSpec,
};
use oga_engine::search::{keep_best, segment_task_result, Portfolio};
use oga_engine::trajectory::{Machine, Run};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The output of `prepare`: everything the segments and the verification need.
pub struct Prepared {
    pub machine: Machine,
    pub problem: Problem,
    /// `K*`: the reference gains of every axis.
    pub reference_gains: PerAxis<Gains>,
    /// Present when `K*` was calibrated rather than given.
    pub calibration: Option<Calibration>,
    /// Present when the restart point is the calibrated best fixed gains and `K*` is not.
    pub restart_calibration: Option<Calibration>,
    /// What the pre-pass found, with `restart: prepass`.
    pub prepass: Option<PrepassOutcome>,
    pub reference_run: Run,
    /// Seconds REF's simulation over the whole trajectory took on this worker when the job was
    /// prepared or loaded: one *pass*, the unit of a task's remaining time ([`crate::eta`]).
    pub pass_s: f64,
    /// What the program's reader applied and ignored, when the trajectory is a program.
    pub program: Option<Notes>,
    /// What the planner made of the tool path.
    pub plan: Option<PlanSummary>,
}

/// A job's planned machine and the axes it tunes and calibrates: what its calibrate tasks and
/// its prepare task both start from.
pub struct Setup {
    machine: Machine,
    provenance: Provenance,
    tuned: Vec<Axis>,
    /// The tuned axes without reference gains, sorted: `K*` is calibrated on them.
    to_calibrate: Vec<Axis>,
    /// The starting gains of every axis (the reference gains given, else the profile's).
    start: PerAxis<Gains>,
}

/// Plans the trajectory and finds the axes to tune and to calibrate; refuses a job with
/// nothing to tune, too many combinations for an exact evaluator, or a KP range beyond the
/// stability bound.
pub fn setup(spec: &JobSpec, profile: MachineProfile) -> Result<Setup, WorkerError> {
    let (machine, provenance) = build_machine(spec, profile)?;
    let tuned = match &spec.search.axes {
        Some(axes) => axes.clone(),
        None => machine.trajectory.moving_axes(),
    };
    if tuned.is_empty() {
        return Err(FieldError::new(
            "search.axes",
            "no axis moves while cutting: nothing to tune",
        )
        .into());
    }
    let combos = spec.search.combinations(tuned.len());
    if combos > MAX_COMBINATIONS && spec.search.evaluator.resolve(combos).is_exact() {
        return Err(FieldError::new("search.levels", combinations_over_limit(combos)).into());
    }
    let start = spec.start_gains(&machine.profile);
    let to_calibrate = spec.calibrated_axes(&tuned);
    oga_engine::stability::check_ranges(&machine.profile, &tuned)
        .map_err(|e| e.within("machine"))?;
    Ok(Setup {
        machine,
        provenance,
        tuned,
        to_calibrate,
        start,
    })
}

impl Setup {
    /// The calibration of `K*` on the axes without reference gains, ready for its descents
    /// (`Case::Both`: `K*` is the best fixed pair whatever the search's case). With no axis to
    /// calibrate each descent descends on none and ends where it starts.
    fn calibration(&self) -> Result<Descents, WorkerError> {
        Ok(calibration(
            &self.machine,
            &self.to_calibrate,
            self.start,
            Case::Both,
        )?)
    }

    /// Descents `0 .. n` in one process: the calibrate tasks' descents, bit for bit, sharing
    /// the responses they simulate.
    pub fn calibration_descents(&self, n: usize) -> Result<Vec<Descent>, WorkerError> {
        Ok(calibration_descents(
            &self.machine,
            &self.to_calibrate,
            self.start,
            Case::Both,
            0..n,
        )?)
    }
}

/// A job's calibration kept by a worker between its calibrate tasks: the planned machine and
/// every response its descents simulated. A worker that runs several descents of one job (the
/// first free worker takes the next descent) simulates each response once, as `oga-worker run`
/// does; each descent is the same bits either way, since a response is a pure function of its
/// axis and grid point.
pub struct Calibrating {
    setup: Setup,
    descents: Descents,
}

impl Calibrating {
    /// Plans the job and chooses its calibration's windows.
    pub fn new(spec: &JobSpec, profile: MachineProfile) -> Result<Self, WorkerError> {
        let setup = setup(spec, profile)?;
        let descents = setup.calibration()?;
        Ok(Calibrating { setup, descents })
    }

    /// Descent `index` (0: from the starting gains; i: the check's i-th seeded start): a
    /// `calibrate` task.
    pub fn descent(&self, index: usize) -> Descent {
        self.descents.descent(&self.setup.machine, index)
    }

    /// Axis responses simulated so far, by every descent run here.
    pub fn simulated(&self) -> usize {
        self.descents.simulated()
    }
}

/// [`setup`], then `K*` (joined from the calibrate tasks' `descents`, in start order, or given
/// by the job's reference gains), the restart point when it is calibrated, and REF: the
/// `prepare` task. Without `descents` a job that calibrates runs them here, one after the other
/// sharing their responses (a job queued by a server from before calibrate tasks). With `restart: prepass` the restart point
/// is still `K*` here; the pre-pass of each search follows ([`Prepared::prepass_searches`]).
pub fn prepare_base(
    spec: &JobSpec,
    profile: MachineProfile,
    descents: Option<Vec<Descent>>,
) -> Result<Prepared, WorkerError> {
    prepare_from(spec, setup(spec, profile)?, descents)
}

/// [`prepare_base`] on a job already set up.
fn prepare_from(
    spec: &JobSpec,
    setup: Setup,
    descents: Option<Vec<Descent>>,
) -> Result<Prepared, WorkerError> {
    let Setup {
        machine,
        provenance: Provenance { program, plan },
        tuned,
        to_calibrate,
        start,
    } = setup;
    let calibration = match descents {
        _ if to_calibrate.is_empty() => None,
        Some(descents) => {
            if descents.first().is_some_and(|d| d.axes != to_calibrate) {
                return Err(FieldError::new(
                    "calibration_results",
                    "the descents calibrate other axes than the job's",
                )
                .into());
            }
            Some(join_descents(&machine, &descents)?)
        }
        None => Some(calibrate(
            &machine,
            &to_calibrate,
            start,
            spec.search.calibration_starts,
        )?),
    };
    let reference_gains = calibration.as_ref().map_or(start, |c| c.gains);
    let (reference_run, pass_s) = timed(|| machine.simulate_constant(reference_gains));
    let problem = Problem::new(&machine.profile, &spec.search, &tuned, reference_gains);
    // The restart point (docs/model.md §12): `K*`, or the best fixed values of the gains the case tunes.
    let calibrated_k_star = calibration.is_some() && to_calibrate.len() == tuned.len();
    let restart_calibration = match spec.search.restart {
        Restart::Calibrated if !(calibrated_k_star && spec.search.case == Case::Both) => {
            Some(calibrate_gains(
                &machine,
                &tuned,
                reference_gains,
                spec.search.case,
                spec.search.calibration_starts,
            )?)
        }
        _ => None,
    };
    let problem = match &restart_calibration {
        Some(c) => {
            let restart = problem.offsets_of(&c.gains);
            problem.with_restart(restart)
        }
        None => problem,
    };
    Ok(Prepared {
        machine,
        problem,
        reference_gains,
        calibration,
        restart_calibration,
        prepass: None,
        reference_run,
        pass_s,
        program,
        plan,
    })
}

/// `f()` and the seconds it took.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let value = f();
    (value, t.elapsed().as_secs_f64())
}

impl Prepared {
    /// The searches whose pre-pass chooses the restart point (docs/model.md §12): with `restart:
    /// prepass`, one per search of the portfolio, until their outcome is joined in; else none.
    pub fn prepass_searches(&self) -> Vec<Option<Member>> {
        match self.prepass {
            Some(_) => Vec::new(),
            None => prepass_searches(self.problem.options()),
        }
    }

    /// The job restarting where the joined pre-pass chose.
    pub fn with_prepass(mut self, outcome: PrepassOutcome) -> Prepared {
        self.problem = self.problem.with_restart(outcome.restart);
        self.prepass = Some(outcome);
        self
    }

    /// The serialisable part, as a `prepare` task delivers it.
    pub fn artifact(&self) -> PreparedArtifact {
        PreparedArtifact {
            trajectory: self.machine.trajectory.clone(),
            tuned: self.problem.tuned().to_vec(),
            reference_gains: self.reference_gains,
            calibration: self.calibration.clone(),
            restart: self.problem.restart(),
            restart_calibration: self.restart_calibration.clone(),
            prepass: self.prepass.clone(),
            plan: self.plan.clone(),
            segments: segments(self),
            ref_mean_abs_um: self
                .reference_run
                .contour_summary(&self.machine.trajectory.cutting)
                .mean_abs_um,
        }
    }

    /// Rebuilds the prepared job from its artefact (deterministically: the reference path and
    /// REF are computed again from the stored trajectory and `K*`).
    pub fn from_artifact(
        spec: &JobSpec,
        profile: MachineProfile,
        artifact: PreparedArtifact,
    ) -> Result<Prepared, WorkerError> {
        artifact.trajectory.validate()?;
        let (tool, program) = spec.tool_and_notes(&profile)?;
        let machine = spec.machine(profile, tool, artifact.trajectory)?;
        let (reference_run, pass_s) = timed(|| machine.simulate_constant(artifact.reference_gains));
        let problem = Problem::new(
            &machine.profile,
            &spec.search,
            &artifact.tuned,
            artifact.reference_gains,
        )
        .with_restart(artifact.restart);
        Ok(Prepared {
            machine,
            problem,
            reference_gains: artifact.reference_gains,
            calibration: artifact.calibration,
            restart_calibration: artifact.restart_calibration,
            prepass: artifact.prepass,
            reference_run,
            pass_s,
            program,
            plan: artifact.plan,
        })
    }
}

/// The segments of a prepared job (the same plan offline and on the server).
pub fn segments(prepared: &Prepared) -> Vec<SegmentSpec> {
    plan_segments(&prepared.machine.trajectory, prepared.problem.options())
}

/// Searches one segment from the prefix with `K*`, calling `on_step` after each step.
pub fn run_segment(
    prepared: &Prepared,
    segment: SegmentSpec,
    on_step: &mut dyn FnMut(),
) -> SegmentResult {
    let problem = prepared.problem.member(segment.member);
    let mut ev = evaluator_for(&problem);
    let mut run = SegmentRun::start(&prepared.machine, &problem, segment);
    while run.step(ev.as_mut()).is_some() {
        on_step();
    }
    segment_task_result(&prepared.machine, &prepared.problem, run.finish())
}

/// The hand-over of a job's segments to the true stitched run (docs/model.md §12), fresh or resumed
/// from a verify task's checkpoint; with `reconcile` every differing segment is searched again.
/// Where a segment was searched several times (`preset: extended`), the best search is kept
/// first (deterministically, so a resumed hand-over sees the same segments).
pub fn hand_over(
    prepared: &Prepared,
    results: Vec<SegmentResult>,
    checkpoint: Option<HandOverCheckpoint>,
) -> Result<(HandOver<'_>, Portfolio), WorkerError> {
    let merge = merges(prepared);
    let (m, p) = (&prepared.machine, &prepared.problem);
    let (results, portfolio) = keep_best(m, p, results);
    let h = match checkpoint {
        Some(cp) => HandOver::resume(m, p, results, merge, cp)?,
        None => HandOver::new(m, p, results, merge),
    };
    Ok((h, portfolio))
}

/// Whether the job's hand-over keeps a segment's choices from where a seam search meets them
/// (every job but one with `reconcile`).
fn merges(prepared: &Prepared) -> bool {
    !prepared.problem.options().reconcile
}

/// Everything `run` produces.
pub struct JobOutcome {
    pub report: Report,
    pub schedule: Schedule,
    pub prepared: Arc<Prepared>,
    pub run: Run,
    /// With [`Replays::VerifyShare`]: the schedule on the verify's share of the perturbed models.
    pub on_models: Option<ScheduleOnModels>,
    /// With [`Replays::VerifyShare`]: the verify's share of the held-out replays.
    pub held_out_part: Option<HeldOutPart>,
}

/// The models the verify task replays the schedule on, against REF there (the reference task's
/// replays), as follows.
#[derive(Clone, Copy, Debug)]
pub enum Replays<'a> {
    /// Every perturbed and every held-out model: the report's robustness and held-out figures
    /// are whole.
    All(&'a ReferenceOnModels),
    /// A job with a robustness task: the perturbed models that task leaves (`TASK_MODELS..`,
    /// now none) and the held-out models before `TASK_HELD_OUT_FROM`; the report's robustness
    /// and held-out figures are left to the server, which joins both tasks' replays.
    VerifyShare(&'a ReferenceOnModels),
}

impl<'a> Replays<'a> {
    fn reference(self) -> &'a ReferenceOnModels {
        match self {
            Replays::All(r) | Replays::VerifyShare(r) => r,
        }
    }
}

impl JobOutcome {
    /// The series the job's plots show, from the true stitched run.
    pub fn figures(&self) -> oga_api::figures::Figures {
        let p = &self.prepared;
        oga_api::figures::Figures::of(
            &p.machine,
            &p.problem,
            &self.schedule,
            &p.reference_run,
            &self.run,
        )
    }
}

/// Runs a whole job in one process, walking the task graph a server walks
/// ([`oga_api::workflow::steps`]): the tasks a step makes run here, side by side where the
/// server would lease them to several workers (the calibration's descents in turn, sharing
/// their responses; each result is a pure function of its task, so the order changes no bit).
/// `progress(done, total)` is called after each search step.
pub fn run_job(
    spec: &JobSpec,
    profile: MachineProfile,
    progress: &mut (dyn FnMut(usize, usize) + Send),
) -> Result<JobOutcome, WorkerError> {
    use oga_api::workflow::{steps, submitted, Completed, Step};
    let t0 = Instant::now();
    // Planned once here; a server's calibrate and prepare tasks each plan it again.
    let mut setup = Some(setup(spec, profile)?);
    let mut descents = None;
    let mut prepared: Option<Prepared> = None;
    let mut timing = Timing::default();
    let mut prepasses = Vec::new();
    let mut searched: Option<(Vec<SegmentResult>, ReferenceOnModels)> = None;
    let mut verify = None;
    let mut finished = false;
    let descents_to_make = spec.calibration_descents(&setup.as_ref().expect("set up").tuned);
    let mut pending: std::collections::VecDeque<Step> = submitted(descents_to_make).into();
    let progress = Mutex::new(progress);
    // The prepared job, once the prepare step has made it.
    fn made(prepared: &mut Option<Prepared>) -> &Prepared {
        prepared
            .as_ref()
            .expect("the task graph prepares the job first")
    }
    while let Some(step) = pending.pop_front() {
        match step {
            Step::MakeCalibrations(n) => {
                let s = setup.as_ref().expect("set up before the prepare step");
                descents = Some(s.calibration_descents(n)?);
                pending.extend(steps(Completed::Calibrate { pending: 0 }, true));
            }
            Step::MakePrepare => {
                let s = setup.take().expect("one prepare step");
                let p = prepare_from(spec, s, descents.take())?;
                pending.extend(steps(
                    Completed::Prepare {
                        prepasses: p.prepass_searches(),
                    },
                    true,
                ));
                prepared = Some(p);
            }
            Step::MakePrepasses(searches) => {
                let prepared = made(&mut prepared);
                prepasses = searches
                    .par_iter()
                    .map(|&m| member_prepass(&prepared.machine, &prepared.problem, m, &mut || {}))
                    .collect();
                pending.extend(steps(Completed::Prepass { pending: 0 }, true));
            }
            Step::JoinPrepasses => {
                let joined = combine_prepasses(std::mem::take(&mut prepasses))
                    .expect("a job has at least one search");
                prepared = prepared.take().map(|p| p.with_prepass(joined));
            }
            Step::StartSearch => {
                let prepared = made(&mut prepared);
                timing.prepare_s = t0.elapsed().as_secs_f64();
                let t1 = Instant::now();
                let specs = segments(prepared);
                let total: usize = specs.iter().map(|s| s.steps()).sum();
                let done = AtomicUsize::new(0);
                // Segments (and a portfolio's searches of one piece) are independent of each
                // other; this matters for the small single-gain searches, whose steps are too
                // short to keep both cores busy alone. REF on the perturbed models needs only the
                // prepared job: beside them, as the server's reference task.
                let (results, reference) = rayon::join(
                    || -> Vec<SegmentResult> {
                        specs
                            .par_iter()
                            .map(|&s| {
                                run_segment(prepared, s, &mut || {
                                    let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                                    (progress.lock().expect("no panics while holding"))(d, total);
                                })
                            })
                            .collect()
                    },
                    || reference_on_models(&prepared.machine, prepared.reference_gains),
                );
                timing.segments_s = t1.elapsed().as_secs_f64();
                searched = Some((results, reference));
            }
            // Every segment and the reference are done once the search ran: the verify task,
            // which here replays the schedule on every perturbed model itself.
            Step::UnblockVerify => {
                let Some((results, reference)) = searched.take() else {
                    continue;
                };
                verify = Some((results, reference));
                pending.extend(steps(Completed::Verify { waits: false }, true));
            }
            Step::FinishJob => finished = true,
        }
    }
    // The verification, last: it takes the prepared job.
    let prepared = prepared.expect("the task graph prepares the job");
    let (results, reference) = verify.expect("the task graph reaches the verify task");
    assert!(finished, "the task graph ends with the verification");
    verify_task(
        spec,
        Arc::new(prepared),
        results,
        Replays::All(&reference),
        timing,
    )
}

/// Wall times of the phases before the report, s.
#[derive(Clone, Copy, Debug, Default)]
pub struct Timing {
    pub prepare_s: f64,
    pub segments_s: f64,
    /// The hand-over.
    pub seams_s: f64,
}

/// Hands the segments over in one go, stitches, verifies and reports: the `verify` task.
pub fn verify_task(
    spec: &JobSpec,
    prepared: Arc<Prepared>,
    results: Vec<SegmentResult>,
    replays: Replays<'_>,
    mut timing: Timing,
) -> Result<JobOutcome, WorkerError> {
    let (approximation, approximation_s) = timed(|| approximation(&prepared));
    let t1 = Instant::now();
    let (mut h, portfolio) = hand_over(&prepared, results, None)?;
    while h.step().is_some() {}
    let (results, repairs) = h.finish();
    timing.seams_s = t1.elapsed().as_secs_f64();
    let parts = Concluded {
        results,
        seams: repairs,
        portfolio,
        approximation,
        approximation_s,
    };
    conclude(spec, prepared, parts, replays, timing, &mut |_| {})
}

/// The approximate evaluator measured against the exact one on a short window
/// ([`measure_approximation`]); `None` where the job's evaluator is exact. It needs only the
/// prepared job, so a verify task measures it first: its cost is neither a number of passes nor
/// of steps, and first it leaves the task without an estimate only at its start. (A task stopped
/// or cancelled during it hears so after it, and a new attempt measures it again.)
pub fn approximation(prepared: &Prepared) -> Option<ApproximationCheck> {
    approximation_window(
        &prepared.machine,
        &prepared.problem,
        prepared.problem.options().approximation_steps,
    )
    .and_then(|w| measure_approximation(&prepared.machine, &prepared.problem, w))
}

/// The hand-over's outcome and the approximation check: what [`conclude`] reports on.
pub struct Concluded {
    pub results: Vec<SegmentResult>,
    pub seams: Vec<SeamRepair>,
    pub portfolio: Portfolio,
    pub approximation: Option<ApproximationCheck>,
    /// Seconds the approximation check took; the report counts them in the verification's time.
    pub approximation_s: f64,
}

/// A robustness task: the segments handed over and stitched as the verify task does (the same
/// pure function, so the same schedule: a replay of the true run, plus the seam searches at inner
/// seams and where a kept gain change breaks §7 from the true state), and the schedule on the
/// first [`TASK_MODELS`] perturbed models and on the held-out models from
/// [`TASK_HELD_OUT_FROM`] on, named by the schedule it replayed.
pub fn robustness_share(
    prepared: &Prepared,
    results: Vec<SegmentResult>,
    on: &mut dyn FnMut(Event),
) -> Result<RobustnessShare, WorkerError> {
    let (mut h, _) = hand_over(prepared, results, None)?;
    while h.step().is_some() {
        let (done, total) = h.progress();
        on(Event::Steps(done, total));
    }
    on(Event::StageDone);
    let (results, _) = h.finish();
    let n = prepared.machine.trajectory.len();
    let schedule =
        stitch(&prepared.problem, n, &results).map_err(|e| FieldError::new("segments", e))?;
    let on_models = schedule_on_models(&prepared.machine, &schedule, 0..TASK_MODELS);
    on(Event::StageDone);
    Ok(RobustnessShare {
        schedule: schedule_doc(&prepared.machine, &schedule).content_hash(),
        on_models,
        held_out: Some(schedule_on_held_out(
            &prepared.machine,
            &schedule,
            TASK_HELD_OUT_FROM..variants().len(),
        )),
    })
}

/// The hand-over's stage of a verify or robustness task that hands `results` over. One that
/// will search has no estimate until its searches have a rate of their own: their cost is a
/// search step's, which a pass does not predict (on the whole impeller 70 s, against the 2.6 s
/// of [`HAND_OVER_PRIOR_PASSES`]). One that only replays starts from that prior.
pub fn hand_over_stage(prepared: &Prepared, results: &[SegmentResult]) -> Stage {
    if hand_over_searches(results, merges(prepared)) {
        Stage::stepped(None)
    } else {
        Stage::stepped(Some(HAND_OVER_PRIOR_PASSES))
    }
}

/// The stages of a robustness task: the hand-over (`hand_over`, [`hand_over_stage`]), the
/// schedule on the first [`TASK_MODELS`] perturbed models (a pass each), then on its held-out
/// models.
pub fn robustness_stages(hand_over: Stage) -> Vec<Stage> {
    vec![
        hand_over,
        Stage::passes(TASK_MODELS as f64),
        Stage::passes(held_out_passes(variants().len() - TASK_HELD_OUT_FROM)),
    ]
}

/// Passes of the replays on `models` held-out models, side by side on the worker's threads: one
/// round per model on each thread.
fn held_out_passes(models: usize) -> f64 {
    let rounds = models.div_ceil(rayon::current_num_threads().max(1));
    HELD_OUT_PASSES * rounds as f64
}

/// The stages of a verify task, in the order it runs them: the approximation check (no
/// estimate) and the hand-over (`hand_over`, [`hand_over_stage`]), whose ends the task reports,
/// then [`conclude`]'s, which reports [`Event::StageDone`] after each, and last the delivery of
/// the result.
pub fn verify_stages(hand_over: Stage, replays: Replays<'_>) -> Vec<Stage> {
    let mut stages = vec![Stage::unknown(), hand_over, Stage::passes(VERIFY_PASSES)];
    let (perturbed, held_out) = match replays {
        Replays::All(_) => (cases().len(), variants().len()),
        Replays::VerifyShare(_) => (
            cases().len().saturating_sub(TASK_MODELS),
            TASK_HELD_OUT_FROM,
        ),
    };
    stages.push(Stage::passes(perturbed as f64));
    stages.push(Stage::passes(DENSE_PASSES));
    stages.push(Stage::passes(held_out_passes(held_out)));
    stages.push(Stage::passes(DELIVERY_PASSES));
    stages
}

/// Stitches handed-over segments, verifies the true run and builds the report: the end of the
/// `verify` task. `on` hears [`Event::StageDone`] after each stage of [`verify_stages`] it runs.
pub fn conclude(
    spec: &JobSpec,
    prepared: Arc<Prepared>,
    parts: Concluded,
    replays: Replays<'_>,
    timing: Timing,
    on: &mut dyn FnMut(Event),
) -> Result<JobOutcome, WorkerError> {
    let Concluded {
        results,
        seams,
        portfolio,
        approximation,
        approximation_s,
    } = parts;
    let t2 = Instant::now();
    let n = prepared.machine.trajectory.len();
    let schedule =
        stitch(&prepared.problem, n, &results).map_err(|e| FieldError::new("segments", e))?;
    let (run, verification) = verify(
        &prepared.machine,
        &prepared.problem,
        &schedule,
        &prepared.reference_run,
    );
    on(Event::StageDone);
    let (robustness, on_models) = match replays {
        Replays::All(reference) => {
            let whole = assess(
                &prepared.machine,
                reference,
                &schedule,
                verification.improvement_pct,
            )
            .ok_or_else(|| {
                FieldError::new(
                    "reference.mean_abs_um",
                    "needs one mean per perturbed model of the robustness check",
                )
            })?;
            on(Event::StageDone);
            (Some(whole), None)
        }
        Replays::VerifyShare(_) => {
            let models = TASK_MODELS..cases().len();
            let share = schedule_on_models(&prepared.machine, &schedule, models);
            on(Event::StageDone);
            (None, Some(share))
        }
    };
    let dense = report::dense_metrics(spec, &prepared, &run)?;
    on(Event::StageDone);
    let reference_um = &replays.reference().held_out_um;
    let missing = || FieldError::new("reference.held_out_um", "needs one mean per held-out model");
    let (held_out, held_out_part) = match replays {
        Replays::All(_) => {
            let whole = held_out(
                &prepared.machine,
                reference_um,
                &schedule,
                verification.improvement_pct,
            );
            (Some(whole.ok_or_else(missing)?), None)
        }
        Replays::VerifyShare(_) => {
            let part = held_out_part(
                &prepared.machine,
                reference_um,
                &schedule,
                TASK_HELD_OUT_FROM,
            );
            (None, Some(part.ok_or_else(missing)?))
        }
    };
    on(Event::StageDone);
    let t_verify = t2.elapsed().as_secs_f64() + approximation_s;

    let report = report::build(
        spec,
        &prepared,
        report::Searched {
            results: &results,
            seams: &seams,
            portfolio: &portfolio,
        },
        report::Verified {
            run: &run,
            verification: &verification,
            robustness,
            held_out,
            gain_activity: schedule_activity(
                &schedule,
                prepared.problem.tuned(),
                prepared.machine.profile.ipo_period_s,
            ),
            dense,
            approximation,
        },
        timing,
        t_verify,
    );
    Ok(JobOutcome {
        report,
        schedule,
        prepared,
        run,
        on_models,
        held_out_part,
    })
}

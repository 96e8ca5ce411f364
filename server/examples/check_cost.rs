//! What the server's result checks cost beside the job they check: runs a job offline as a
//! worker would, then times the checks a `prepare` and a `verify` result get on delivery
//! (`oga_server::checks::check_delivery`: the server's own plan, the schedule's gains and the
//! schedule simulated once more, on the nominal and on every held-out model).
//!
//! `cargo run --release -p oga-server --example check_cost -- [job.json]` (default: the wave
//! example, 10 passes, case `kf`).

use oga_api::wire::{TaskKind, VerifyArtifact};
use oga_server::checks::{check_delivery, TaskContext};
use std::time::Instant;

fn main() {
    let spec = match std::env::args().nth(1) {
        Some(path) => {
            let text = std::fs::read_to_string(&path).expect("a readable job file");
            oga_api::spec::JobSpec::from_json(&text).expect("a valid job")
        }
        None => {
            let mut spec = oga_api::spec::JobSpec::wave_example(10);
            spec.search.case = oga_engine::search::Case::Kf;
            spec
        }
    };
    let spec_text = serde_json::to_string(&spec).expect("specs serialise");
    let profile = spec.validate().expect("a valid profile");
    let t = Instant::now();
    let out = oga_worker::job::run_job(&spec, profile, &mut |_, _| {}).expect("the job runs");
    let job_s = t.elapsed().as_secs_f64();
    let prepared = serde_json::to_string(&out.prepared.artifact()).expect("artefacts serialise");
    let verified = serde_json::to_string(&VerifyArtifact {
        schedule: oga_worker::job::schedule_doc(&out.prepared.machine, &out.schedule),
        report: out.report,
        plots: None,
        on_models: None,
        held_out_part: None,
    })
    .expect("verifications serialise");
    let timed = |kind: TaskKind, prepared_text: Option<String>, result: &str| {
        let context = TaskContext {
            kind,
            spec: spec_text.clone(),
            prepared: prepared_text,
        };
        let t = Instant::now();
        check_delivery(&context, result.to_string()).expect("an honest result passes");
        t.elapsed().as_secs_f64()
    };
    let prepare_s = timed(TaskKind::Prepare, None, &prepared);
    let verify_s = timed(TaskKind::Verify, Some(prepared.clone()), &verified);
    let samples = out.prepared.machine.trajectory.len();
    println!(
        "samples {samples}  job {job_s:.1} s  checks: prepare {prepare_s:.2} s, verify {verify_s:.2} s, \
         together {:.2} s = {:.1} % of the job",
        prepare_s + verify_s,
        100.0 * (prepare_s + verify_s) / job_s
    );
}

//! What one replay of a whole job costs on each model a verify or robustness task replays the
//! schedule on (the split point `robustness::TASK_MODELS` is chosen from these):
//! `cargo run --release -p oga-worker --example replay_cost -- job.json`.
//! Prints the wall time of one replay with the reference gains held on the nominal model, on a
//! perturbed one and on every held-out model, on one thread, with REF's mean |ε_C| there.

use oga_engine::heldout::{replay, variants};
use oga_engine::robustness::reference_on_models;
use oga_worker::offline::{build_machine, load_job};
use std::time::Instant;

fn main() {
    let job = std::env::args().nth(1).expect("give a job spec file");
    let (spec, profile) = load_job(Some(std::path::Path::new(&job)), None).expect("a valid job");
    let (machine, _) = build_machine(&spec, profile).expect("a plannable job");
    let gains = spec.start_gains(&machine.profile);
    let cutting = &machine.trajectory.cutting;
    println!("{} samples", machine.trajectory.len());
    let t = Instant::now();
    let mean = machine
        .simulate_constant(gains)
        .contour_summary(cutting)
        .mean_abs_um;
    println!("{:7.2} s  {mean:.6} µm  nominal", t.elapsed().as_secs_f64());
    for v in variants() {
        let t = Instant::now();
        let mean = replay(&machine, v.form, |_| gains)
            .contour_summary(cutting)
            .mean_abs_um;
        println!(
            "{:7.2} s  {mean:.6} µm  held out: {}",
            t.elapsed().as_secs_f64(),
            v.name
        );
    }
    let t = Instant::now();
    let all = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a pool")
        .install(|| reference_on_models(&machine, gains));
    println!(
        "{:7.2} s  the reference task ({} perturbed and {} held-out models)",
        t.elapsed().as_secs_f64(),
        all.mean_abs_um.len(),
        all.held_out_um.len()
    );
}

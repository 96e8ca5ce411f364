//! Calibration of `K*` by both methods on one job, side by side (the long-part issue's
//! benchmark): `cargo run --release -p oga-worker --example calibration -- job.json [whole]`.
//! Prints, per method, the wall time, the simulations and contour evaluations, `K*` of the tuned
//! axes and its mean |ε_C| on the whole trajectory; with both, the gap between them. Then each
//! descent of the windowed method alone on one thread, as a calibrate task runs it on a worker
//! of one thread that has run no other descent of the job; then the descents in turn on one
//! thread sharing their responses, as such a worker runs them when it is given several of one
//! job's descents (it keeps the responses between them).

use oga_engine::calibrate::{calibrate_with, calibration, calibration_descent, Method};
use oga_worker::offline::{build_machine, load_job};
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let job = args.next().expect("give a job spec file");
    let whole = args.next().is_some_and(|a| a == "whole");
    let (spec, profile) = load_job(Some(std::path::Path::new(&job)), None).expect("a valid job");
    let (machine, _) = build_machine(&spec, profile).expect("a plannable job");
    let tuned = spec
        .search
        .axes
        .clone()
        .unwrap_or_else(|| machine.trajectory.moving_axes());
    let start = spec.start_gains(&machine.profile);
    let mut methods = vec![Method::Windowed];
    if whole {
        methods.push(Method::WholeGrid);
    }
    println!(
        "{} samples, tuned {:?}, case both, {} checking starts",
        machine.trajectory.len(),
        tuned,
        spec.search.calibration_starts
    );
    let mut means = Vec::new();
    for method in methods {
        let t = Instant::now();
        let c = calibrate_with(
            &machine,
            &tuned,
            start,
            oga_engine::search::Case::Both,
            spec.search.calibration_starts,
            method,
        )
        .expect("admissible ranges");
        let gains: Vec<String> = tuned
            .iter()
            .map(|&a| format!("{a} {:.2}/{:.2}", c.gains[a].kp, c.gains[a].kf))
            .collect();
        println!(
            "{method:?}: {:.1} s, {} simulations, {} evaluations, K* {}, mean |ε_C| on the whole {:.4} µm",
            t.elapsed().as_secs_f64(),
            c.simulations,
            c.evaluations,
            gains.join(", "),
            c.mean_abs_um
        );
        means.push(c.mean_abs_um);
    }
    // Each descent alone on one thread, as a calibrate task on a worker of one thread runs it:
    // their sum is the calibration's cost on one such worker, their largest its wall time with
    // one worker per descent.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a thread");
    let mut seconds = Vec::new();
    for i in 0..=spec.search.calibration_starts {
        let t = Instant::now();
        let d = one
            .install(|| {
                calibration_descent(&machine, &tuned, start, oga_engine::search::Case::Both, i)
            })
            .expect("admissible ranges");
        seconds.push(t.elapsed().as_secs_f64());
        println!(
            "descent {i} on one thread: {:.1} s, {} evaluations, {:.4} µm on the windows",
            seconds[i], d.evaluations, d.windows_mean_abs_um
        );
    }
    let alone: f64 = seconds.iter().sum();
    let longest = seconds.iter().copied().fold(0.0, f64::max);
    // In turn on one thread, sharing: the cost of each after the ones before it (the first
    // with the choice of the windows, as each descent alone has).
    let t = Instant::now();
    let shared = one
        .install(|| calibration(&machine, &tuned, start, oga_engine::search::Case::Both))
        .expect("admissible ranges");
    let mut windows_s = t.elapsed().as_secs_f64();
    let mut in_turn = Vec::new();
    for i in 0..=spec.search.calibration_starts {
        let t = Instant::now();
        let before = shared.simulated();
        one.install(|| shared.descent(&machine, i));
        in_turn.push(t.elapsed().as_secs_f64() + std::mem::take(&mut windows_s));
        println!(
            "descent {i} on one thread after those before it: {:.1} s, simulated {} responses",
            in_turn[i],
            shared.simulated() - before
        );
    }
    let sharing: f64 = in_turn.iter().sum();
    println!(
        "calibrate tasks on workers of one thread: {sharing:.1} s on one (each descent alone: \
         {alone:.1} s), {longest:.1} s with one per descent"
    );
    if let [windowed, whole] = means[..] {
        println!(
            "gap: windowed − whole grid = {:+.4} µm ({:+.2} %)",
            windowed - whole,
            100.0 * (windowed / whole - 1.0)
        );
    }
}

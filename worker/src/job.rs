//! One whole job in one process: prepare (plan, calibrate, REF) → segments → verify.
//!
//! The same three phases are the server's `prepare`, `segment` and `verify` tasks; here they run
//! one after the other, the segments sequentially, each using every thread for its combinations.

use crate::offline::{build_machine, gains_map, trajectory_summary, TrajectorySummary};
use crate::CliError;
use oga_api::spec::JobSpec;
use oga_api::wire::{PreparedArtifact, ScheduleDoc, ScheduleRow};
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::calibrate::{calibrate, calibrate_gains, Calibration};
use oga_engine::contour::ErrorSummary;
use oga_engine::drive::Gains;
use oga_engine::profile::{FieldError, MachineProfile};
use oga_engine::search::options::MAX_COMBINATIONS;
use oga_engine::search::restart::prepass;
use oga_engine::search::verify::{Exceedances, Violation};
use oga_engine::search::{
    plan_segments, stitch, verify, Boundary, Case, Evaluator, EvaluatorKind, HandOver,
    HandOverCheckpoint, PerCombination, Problem, Restart, Schedule, SeamRepair, SegmentResult,
    SegmentRun, SegmentSpec, Separable, Verification,
};
use oga_engine::trajectory::{Machine, Run};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::Arc;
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
    pub reference_run: Run,
}

/// Plans the trajectory, finds `K*` (or takes the job's reference gains) and simulates REF.
pub fn prepare(spec: &JobSpec, profile: MachineProfile) -> Result<Prepared, CliError> {
    let machine = build_machine(spec, profile)?;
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
    if combos > MAX_COMBINATIONS {
        return Err(FieldError::new(
            "search.levels",
            format!("{combos} combinations per step exceed the limit {MAX_COMBINATIONS}"),
        )
        .into());
    }
    let defaults = machine.profile.axes.map(|_, p| p.default_gains);
    let start = spec.reference_gains.map_or(defaults, |g| g.or(&defaults));
    let to_calibrate: Vec<Axis> = tuned
        .iter()
        .copied()
        .filter(|&a| spec.reference_gains.and_then(|g| g.get(a)).is_none())
        .collect();
    oga_engine::stability::check_ranges(&machine.profile, &tuned)
        .map_err(|e| e.within("machine"))?;
    let calibration = if to_calibrate.is_empty() {
        None
    } else {
        Some(calibrate(&machine, &to_calibrate, start)?)
    };
    let reference_gains = calibration.as_ref().map_or(start, |c| c.gains);
    let reference_run = machine.simulate_constant(reference_gains);
    let problem = Problem::new(&machine.profile, &spec.search, &tuned, reference_gains);
    // The restart point (DESIGN §12): `K*`, or the best fixed values of the gains the case tunes.
    let calibrated_k_star = calibration.is_some() && to_calibrate.len() == tuned.len();
    let restart_calibration = match spec.search.restart {
        Restart::Calibrated if !(calibrated_k_star && spec.search.case == Case::Both) => Some(
            calibrate_gains(&machine, &tuned, reference_gains, spec.search.case)?,
        ),
        _ => None,
    };
    let problem = match &restart_calibration {
        Some(c) => {
            let restart = problem.offsets_of(&c.gains);
            problem.with_restart(restart)
        }
        None if spec.search.restart == Restart::Prepass => {
            let mut ev = evaluator(&problem);
            let mut problem = problem;
            for _ in 0..spec.search.prepass_runs {
                let Some(restart) = prepass(&machine, &problem, ev.as_mut(), &mut || {}) else {
                    break;
                };
                if restart == problem.restart {
                    break;
                }
                problem = problem.with_restart(restart);
            }
            problem
        }
        None => problem,
    };
    Ok(Prepared {
        machine,
        problem,
        reference_gains,
        calibration,
        restart_calibration,
        reference_run,
    })
}

impl Prepared {
    /// The serialisable part, as a `prepare` task delivers it.
    pub fn artifact(&self) -> PreparedArtifact {
        PreparedArtifact {
            trajectory: self.machine.trajectory.clone(),
            tuned: self.problem.tuned.clone(),
            reference_gains: self.reference_gains,
            calibration: self.calibration.clone(),
            restart: self.problem.restart,
            restart_calibration: self.restart_calibration.clone(),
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
    ) -> Result<Prepared, CliError> {
        artifact.trajectory.validate()?;
        let window = oga_engine::contour::Window {
            behind: spec.search.n_b,
            ahead: spec.search.horizon,
        };
        let tool = spec.tool(&profile)?;
        let machine = Machine::new(profile, tool, window, artifact.trajectory);
        let reference_run = machine.simulate_constant(artifact.reference_gains);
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
            reference_run,
        })
    }
}

/// The evaluator a job asks for.
pub fn evaluator(problem: &Problem) -> Box<dyn Evaluator> {
    match problem.options.evaluator {
        EvaluatorKind::Separable => Box::new(Separable::new(problem)),
        EvaluatorKind::PerCombination => Box::new(PerCombination),
    }
}

/// The segments of a prepared job (the same plan offline and on the server).
pub fn segments(prepared: &Prepared) -> Vec<SegmentSpec> {
    plan_segments(&prepared.machine.trajectory, &prepared.problem.options)
}

/// Searches one segment from the prefix with `K*`, calling `on_step` after each step.
pub fn run_segment(
    prepared: &Prepared,
    segment: SegmentSpec,
    on_step: &mut dyn FnMut(),
) -> SegmentResult {
    let mut ev = evaluator(&prepared.problem);
    let mut run = SegmentRun::start(&prepared.machine, &prepared.problem, segment);
    while run.step(ev.as_mut()).is_some() {
        on_step();
    }
    run.finish()
}

/// The hand-over of a job's segments to the true stitched run (DESIGN §12), fresh or resumed
/// from a verify task's checkpoint; with `reconcile` every differing segment is searched again.
pub fn hand_over(
    prepared: &Prepared,
    results: Vec<SegmentResult>,
    checkpoint: Option<HandOverCheckpoint>,
) -> Result<HandOver<'_>, CliError> {
    let merge = !prepared.problem.options.reconcile;
    let (m, p) = (&prepared.machine, &prepared.problem);
    Ok(match checkpoint {
        Some(cp) => HandOver::resume(m, p, results, merge, cp)?,
        None => HandOver::new(m, p, results, merge),
    })
}

/// Summary of |ε_C| in a report.
#[derive(Debug, Serialize)]
pub struct ContourMetrics {
    pub mean_abs_um: f64,
    pub rms_um: f64,
    pub max_abs_um: f64,
    pub p95_abs_um: f64,
    /// Mean tool-tip tracking error `e_t`, µm.
    pub tracking_mean_um: f64,
}

impl ContourMetrics {
    fn of(summary: &ErrorSummary, run: &Run, cutting: &[bool]) -> Self {
        ContourMetrics {
            mean_abs_um: summary.mean_abs_um,
            rms_um: summary.rms_um,
            max_abs_um: summary.max_abs_um,
            p95_abs_um: summary.p95_abs_um,
            tracking_mean_um: ErrorSummary::of(&run.errors.e_t, cutting).mean_abs_um,
        }
    }
}

#[derive(Debug, Serialize)]
pub struct OgaMetrics {
    #[serde(flatten)]
    pub contour: ContourMetrics,
    pub improvement_pct: f64,
    /// Constraint violations on the true stitched run (must be 0).
    pub violations: usize,
    /// The first violations, if any.
    pub violation_samples: Vec<Violation>,
    /// Samples over a limit where holding was no better (allowed by the rule of DESIGN §7).
    pub limit_exceedances: Exceedances,
}

#[derive(Debug, Serialize)]
pub struct SearchMetrics {
    pub case: &'static str,
    pub tuned_axes: Vec<Axis>,
    pub evaluator: &'static str,
    pub horizon: usize,
    pub receding_step: usize,
    /// Search steps, warm-up and reconcile re-runs included.
    pub steps: usize,
    pub combinations_per_step: usize,
    pub scored_mean_per_step: f64,
    pub discarded_total: u64,
    pub threads: usize,
    pub elapsed_s: f64,
}

#[derive(Debug, Serialize)]
pub struct SegmentMetrics {
    pub count: usize,
    /// Target steps per segment (`search.segment_steps`).
    pub steps_per_segment: usize,
    pub warmup_steps: usize,
    pub reconcile: bool,
    /// Where the gains restart after non-cutting motion (`search.restart`).
    pub restart: &'static str,
    /// Boundaries independent by construction (DESIGN §12).
    pub independent_boundaries: usize,
    /// Boundaries inside a cutting run (or every boundary with `restart: carry`).
    pub inner_seams: usize,
    /// Share of the search steps that lie in segments starting at sample 0 or at an independent
    /// boundary and were kept as searched (no warm-up, nothing searched again), 0 … 1.
    pub independent_share: f64,
    /// Warm-up steps searched before inner seams (work done twice by construction).
    pub warmup_steps_searched: usize,
    /// Samples searched again from the true state at the boundaries (verify's sequential work).
    pub seam_steps: usize,
    /// Largest residual at an independent boundary: position difference between the restart
    /// prefix and the true stitched state, nm (nrad for rotary axes).
    pub max_independent_residual_nm: Option<f64>,
    /// Per segment: its boundary, what the hand-over did there, and mean |ε_C| of REF and OGA.
    pub per_segment: Vec<SegmentReport>,
}

/// One segment in the report.
#[derive(Debug, Serialize)]
pub struct SegmentReport {
    pub index: usize,
    pub start: usize,
    pub end: usize,
    pub boundary: Boundary,
    pub warmup: usize,
    /// Samples searched again from the true state at this segment's start.
    pub steps_searched_again: usize,
    /// Position difference between the segment's own start state and the true stitched state,
    /// nm (nrad); `None` for the first segment, which starts from the true state.
    pub residual_nm: Option<f64>,
    /// Largest gain difference at the start, in steps of `δ0`.
    pub gain_gap_steps: i32,
    /// Whether the segment's own choices were kept from some sample on.
    pub merged: bool,
    pub ref_mean_abs_um: f64,
    pub oga_mean_abs_um: f64,
}

/// The restart point and what it alone gives (DESIGN §12).
#[derive(Debug, Serialize)]
pub struct RestartMetrics {
    /// `reference` (`K*`), `calibrated` or `carry`.
    pub kind: &'static str,
    /// The restart gains of the tuned axes.
    pub gains: BTreeMap<String, Gains>,
    /// How the restart gains were found, when they are not `K*`.
    pub calibration: Option<Calibration>,
    /// Mean |ε_C| of the whole trajectory held at the restart gains, µm; with the improvement
    /// over REF it gives alone, so the schedule's own share stays visible.
    pub held_mean_abs_um: f64,
    pub held_improvement_pct: f64,
}

/// The JSON report of `oga-worker run`.
#[derive(Debug, Serialize)]
pub struct Report {
    pub job: Option<String>,
    pub machine: String,
    pub trajectory: TrajectorySummary,
    pub reference_gains: BTreeMap<String, Gains>,
    pub reference_gains_source: &'static str,
    pub calibration: Option<Calibration>,
    #[serde(rename = "ref")]
    pub reference: ContourMetrics,
    /// Samples of REF over a limit.
    pub ref_limit_exceedances: Exceedances,
    pub oga: OgaMetrics,
    pub search: SearchMetrics,
    pub restart: RestartMetrics,
    pub segments: SegmentMetrics,
    pub elapsed_s: BTreeMap<&'static str, f64>,
}

/// Everything `run` produces.
pub struct Outcome {
    pub report: Report,
    pub schedule: Schedule,
    pub prepared: Arc<Prepared>,
    pub run: Run,
}

impl Outcome {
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

/// Runs a whole job; `progress(done, total)` is called after each search step.
pub fn run_job(
    spec: &JobSpec,
    profile: MachineProfile,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Outcome, CliError> {
    let t0 = Instant::now();
    let prepared = prepare(spec, profile)?;
    let t_prepare = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let specs = segments(&prepared);
    let total: usize = specs.iter().map(|s| s.steps()).sum();
    let mut done = 0;
    let results: Vec<SegmentResult> = specs
        .iter()
        .map(|&s| {
            run_segment(&prepared, s, &mut || {
                done += 1;
                progress(done, total);
            })
        })
        .collect();
    let segment_steps = done;
    finish(
        spec,
        Arc::new(prepared),
        results,
        Timing {
            prepare_s: t_prepare,
            segments_s: t1.elapsed().as_secs_f64(),
            segment_steps,
        },
    )
}

/// Wall times and steps of the phases before the hand-over.
#[derive(Clone, Copy, Debug, Default)]
pub struct Timing {
    pub prepare_s: f64,
    pub segments_s: f64,
    pub segment_steps: usize,
}

/// Hands the segments over in one go, stitches, verifies and reports: the `verify` task.
pub fn finish(
    spec: &JobSpec,
    prepared: Arc<Prepared>,
    results: Vec<SegmentResult>,
    timing: Timing,
) -> Result<Outcome, CliError> {
    let t1 = Instant::now();
    let mut h = hand_over(&prepared, results, None)?;
    let mut ev = evaluator(&prepared.problem);
    while h.step(ev.as_mut()).is_some() {}
    let (results, repairs) = h.finish();
    drop(ev);
    let t_seams = t1.elapsed().as_secs_f64();
    report(spec, prepared, results, repairs, timing, t_seams)
}

/// Stitches handed-over segments, verifies the true run and builds the report; `seams_s` is the
/// wall time of the hand-over.
pub fn report(
    spec: &JobSpec,
    prepared: Arc<Prepared>,
    results: Vec<SegmentResult>,
    seams: Vec<SeamRepair>,
    timing: Timing,
    seams_s: f64,
) -> Result<Outcome, CliError> {
    let seam_steps_searched: usize = seams.iter().map(|s| s.steps).sum();
    let t_search = timing.segments_s + seams_s;
    let steps = timing.segment_steps + seam_steps_searched;
    let t_prepare = timing.prepare_s;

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
    let restart = restart_metrics(&prepared, &verification);
    let t_verify = t2.elapsed().as_secs_f64();

    let cutting = &prepared.machine.trajectory.cutting;
    let (mut scored, mut discarded, mut searched) = (0u64, 0u64, 0usize);
    for o in results.iter().flat_map(|r| r.log.iter()) {
        if !o.returning {
            scored += o.scored;
            discarded += o.discarded;
            searched += 1;
        }
    }
    let o = &prepared.problem.options;
    let segments = segment_metrics(&prepared, &results, &seams, &run);
    let report = Report {
        job: spec.name.clone(),
        machine: prepared.machine.profile.name.clone(),
        trajectory: trajectory_summary(&prepared.machine),
        reference_gains: gains_map(&prepared.reference_gains),
        reference_gains_source: if prepared.calibration.is_some() {
            "calibrated"
        } else {
            "job"
        },
        calibration: prepared.calibration.clone(),
        reference: ContourMetrics::of(&verification.reference, &prepared.reference_run, cutting),
        ref_limit_exceedances: verification.reference_exceedances.clone(),
        oga: OgaMetrics {
            contour: ContourMetrics::of(&verification.oga, &run, cutting),
            improvement_pct: verification.improvement_pct,
            violations: verification.violations.len(),
            violation_samples: verification.violations.iter().take(20).cloned().collect(),
            limit_exceedances: verification.oga_exceedances.clone(),
        },
        search: SearchMetrics {
            case: o.case.name(),
            tuned_axes: prepared.problem.tuned.clone(),
            evaluator: o.evaluator.name(),
            horizon: o.horizon,
            receding_step: o.receding_step,
            steps,
            combinations_per_step: prepared.problem.combinations(),
            scored_mean_per_step: scored as f64 / searched.max(1) as f64,
            discarded_total: discarded,
            threads: rayon::current_num_threads(),
            elapsed_s: t_search,
        },
        restart,
        segments,
        elapsed_s: BTreeMap::from([
            ("prepare", t_prepare),
            ("search", t_search),
            ("verify", t_verify),
        ]),
    };
    Ok(Outcome {
        report,
        schedule,
        prepared,
        run,
    })
}

/// The restart point of a job and the run held at it.
fn restart_metrics(prepared: &Prepared, verification: &Verification) -> RestartMetrics {
    let p = &prepared.problem;
    let gains = p.gains(&p.restart);
    let (held_mean_abs_um, held_improvement_pct) = if p.restart == PerAxis::default() {
        (verification.reference.mean_abs_um, 0.0)
    } else {
        let cutting = &prepared.machine.trajectory.cutting;
        let held = prepared
            .machine
            .simulate_constant(gains)
            .contour_summary(cutting)
            .mean_abs_um;
        let r = verification.reference.mean_abs_um;
        (held, if r > 0.0 { 100.0 * (r - held) / r } else { 0.0 })
    };
    RestartMetrics {
        kind: p.options.restart.name(),
        gains: p
            .tuned
            .iter()
            .map(|&a| (a.name().to_string(), gains[a]))
            .collect(),
        calibration: prepared.restart_calibration.clone(),
        held_mean_abs_um,
        held_improvement_pct,
    }
}

/// The segments of a handed-over job, what happened at their boundaries, and their errors.
fn segment_metrics(
    prepared: &Prepared,
    results: &[SegmentResult],
    seams: &[SeamRepair],
    run: &Run,
) -> SegmentMetrics {
    let o = &prepared.problem.options;
    let cutting = &prepared.machine.trajectory.cutting;
    let seam_of = |index: usize| seams.iter().find(|s| s.segment == index);
    let per_segment: Vec<SegmentReport> = results
        .iter()
        .map(|r| {
            let s = r.segment;
            let (a, b) = (s.start + 1, s.end + 1);
            let mean =
                |run: &Run| ErrorSummary::of(&run.errors.eps_c[a..b], &cutting[a..b]).mean_abs_um;
            let seam = seam_of(s.index);
            SegmentReport {
                index: s.index,
                start: s.start,
                end: s.end,
                boundary: s.boundary,
                warmup: s.warmup,
                steps_searched_again: seam.map_or(0, |x| x.steps),
                residual_nm: seam.map(|x| x.residual_nm),
                gain_gap_steps: seam.map_or(0, |x| x.gain_gap_steps),
                merged: seam.is_none_or(|x| x.merged),
                ref_mean_abs_um: mean(&prepared.reference_run),
                oga_mean_abs_um: mean(run),
            }
        })
        .collect();
    let total: usize = results
        .iter()
        .map(|r| r.segment.end - r.segment.start)
        .sum();
    let independent: usize = per_segment
        .iter()
        .filter(|s| s.boundary != Boundary::Inner && s.steps_searched_again == 0)
        .map(|s| s.end - s.start)
        .sum();
    let count = |b: Boundary| per_segment.iter().filter(|s| s.boundary == b).count();
    SegmentMetrics {
        count: results.len(),
        steps_per_segment: o.segment_steps,
        warmup_steps: o.warmup_steps,
        reconcile: o.reconcile,
        restart: o.restart.name(),
        independent_boundaries: count(Boundary::Independent),
        inner_seams: count(Boundary::Inner),
        independent_share: independent as f64 / total.max(1) as f64,
        warmup_steps_searched: results.iter().map(|r| r.segment.warmup).sum(),
        seam_steps: seams.iter().map(|s| s.steps).sum(),
        max_independent_residual_nm: seams
            .iter()
            .filter(|s| s.boundary == Boundary::Independent)
            .map(|s| s.residual_nm)
            .reduce(f64::max),
        per_segment,
    }
}

/// Where `oga-worker run` writes its outputs besides the report.
#[derive(Debug)]
pub struct Outputs {
    /// The schedule: JSON by a `.json` extension, else CSV.
    pub schedule: Option<std::path::PathBuf>,
    /// A directory for the plots, one SVG each.
    pub plots: Option<std::path::PathBuf>,
    /// A directory for the LinuxCNC export (`oga.halstreamer`, `oga.hal`).
    pub linuxcnc: Option<std::path::PathBuf>,
    /// LinuxCNC servo period, s.
    pub servo_period_s: f64,
    /// LinuxCNC axis → joint map.
    pub joints: oga_api::export::JointMap,
}

impl Outcome {
    /// Writes what `outputs` asks for.
    pub fn write(&self, outputs: &Outputs) -> Result<(), CliError> {
        let doc = schedule_doc(&self.prepared.machine, &self.schedule);
        let write = |path: &std::path::Path, text: &str| {
            std::fs::write(path, text).map_err(|e| CliError::File {
                path: path.display().to_string(),
                message: e.to_string(),
            })
        };
        let create_dir = |dir: &std::path::Path| {
            std::fs::create_dir_all(dir).map_err(|e| CliError::File {
                path: dir.display().to_string(),
                message: e.to_string(),
            })
        };
        if let Some(path) = &outputs.schedule {
            let text = if path.extension().is_some_and(|e| e == "json") {
                serde_json::to_string_pretty(&doc).expect("schedules serialise")
            } else {
                doc.to_csv()
            };
            write(path, &text)?;
        }
        if let Some(dir) = &outputs.plots {
            create_dir(dir)?;
            let plots = oga_plots::all(&self.figures()).map_err(|message| CliError::File {
                path: dir.display().to_string(),
                message,
            })?;
            for p in plots {
                write(&dir.join(format!("{}.svg", p.name)), &p.svg)?;
            }
        }
        if let Some(dir) = &outputs.linuxcnc {
            use oga_api::export::{hal_snippet, halstreamer};
            create_dir(dir)?;
            let (servo, map) = (outputs.servo_period_s, &outputs.joints);
            write(
                &dir.join("oga.halstreamer"),
                &halstreamer(&doc, servo, map)?,
            )?;
            write(
                &dir.join("oga.hal"),
                &hal_snippet(&doc, servo, map, "oga.halstreamer")?,
            )?;
        }
        Ok(())
    }
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let gains: Vec<String> = self
            .search
            .tuned_axes
            .iter()
            .map(|a| {
                let g = self.reference_gains[a.name()];
                format!("{a} {:.2}/{:.2}", g.kp, g.kf)
            })
            .collect();
        writeln!(f, "job          {}", self.job.as_deref().unwrap_or("-"))?;
        writeln!(
            f,
            "K* (KP/KF)   {} ({})",
            gains.join(", "),
            self.reference_gains_source
        )?;
        writeln!(
            f,
            "search       case {}, {} steps, {} combinations/step, {} evaluator, {:.1} s on {} threads",
            self.search.case,
            self.search.steps,
            self.search.combinations_per_step,
            self.search.evaluator,
            self.search.elapsed_s,
            self.search.threads
        )?;
        writeln!(
            f,
            "             |ε_C| mean    rms       max       p95  (µm)"
        )?;
        let row = |name: &str, m: &ContourMetrics| {
            format!(
                "{name:<12} {:9.3} {:9.3} {:9.3} {:9.3}",
                m.mean_abs_um, m.rms_um, m.max_abs_um, m.p95_abs_um
            )
        };
        writeln!(f, "{}", row("REF", &self.reference))?;
        writeln!(f, "{}", row("OGA", &self.oga.contour))?;
        writeln!(f, "improvement  {:.2} %", self.oga.improvement_pct)?;
        write!(
            f,
            "constraints  {} violations; {} segments, {} samples searched again at the seams",
            self.oga.violations, self.segments.count, self.segments.seam_steps
        )
    }
}

/// The schedule as served by the API: units, sampling and one row per IPO sample.
pub fn schedule_doc(machine: &Machine, schedule: &Schedule) -> ScheduleDoc {
    let ts = machine.profile.ipo_period_s;
    ScheduleDoc {
        ipo_period_s: ts,
        axes: Axis::ALL.to_vec(),
        kp_unit: "(m/min)/mm for X Y Z, (rad/min)/mrad for A C".into(),
        rows: schedule
            .iter()
            .enumerate()
            .map(|(k, g)| ScheduleRow {
                t_s: k as f64 * ts,
                s_mm: machine.reference.s_mm[k],
                gains: Axis::ALL.iter().map(|&a| [g[a].kp, g[a].kf]).collect(),
            })
            .collect(),
    }
}

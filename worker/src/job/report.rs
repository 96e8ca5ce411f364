//! Engine results → the api's report and schedule document: pure, no I/O.

use super::{Prepared, Timing};
use crate::offline::{gains_map, trajectory_summary};
use oga_api::report::{
    ChordFigures, ContourMetrics, DenseMetrics, GainsSource, OgaMetrics, Report, RestartMetrics,
    SearchMetrics, SegmentMetrics, SegmentReport,
};
use oga_api::spec::JobSpec;
use oga_api::wire::{ScheduleDoc, ScheduleRow};
use oga_engine::activity::GainActivity;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::contour::{improvement_pct, DenseReference, ErrorSummary, ReferencePath};
use oga_engine::error::FieldError;
use oga_engine::heldout::HeldOut;
use oga_engine::robustness::Robustness;
use oga_engine::search::ApproximationCheck;
use oga_engine::search::{
    evaluator_kind, Boundary, Schedule, SeamRepair, SegmentResult, Verification,
};
use oga_engine::search::{Objective, Portfolio};
use oga_engine::trajectory::{Machine, Run};
use std::collections::BTreeMap;

/// The segments' search, as the report counts it.
pub(super) struct Searched<'a> {
    pub results: &'a [SegmentResult],
    pub seams: &'a [SeamRepair],
    pub portfolio: &'a Portfolio,
}

/// The stitched schedule's true run and what was measured on it.
pub(super) struct Verified<'a> {
    pub run: &'a Run,
    pub verification: &'a Verification,
    pub robustness: Option<Robustness>,
    pub held_out: Option<HeldOut>,
    pub gain_activity: Vec<(Axis, GainActivity)>,
    pub dense: Option<DenseMetrics>,
    pub approximation: Option<ApproximationCheck>,
}

/// The report of a verified job. `t_verify` is the verification's wall time, s.
pub(super) fn build(
    spec: &JobSpec,
    prepared: &Prepared,
    searched: Searched<'_>,
    verified: Verified<'_>,
    timing: Timing,
    t_verify: f64,
) -> Report {
    let Searched {
        results,
        seams,
        portfolio,
    } = searched;
    let Verified {
        run,
        verification,
        robustness,
        held_out,
        gain_activity,
        dense,
        approximation,
    } = verified;
    let t_search = timing.segments_s + timing.seams_s;
    let t_prepare = timing.prepare_s;
    let restart = restart_metrics(prepared, verification);
    let cutting = &prepared.machine.trajectory.cutting;
    // Every search counts, kept or not (the kept ones with their seam searches).
    let tally = results
        .iter()
        .fold(portfolio.unkept, |t, r| t.merged(r.tally));
    let o = &prepared.problem.options();
    let segments = segment_metrics(prepared, results, seams, portfolio, run);
    Report {
        job: spec.name.clone(),
        machine: prepared.machine.profile.name.clone(),
        trajectory: trajectory_summary(&prepared.machine, prepared.plan.as_ref()),
        program: prepared.program.clone(),
        reference_gains: gains_map(&prepared.reference_gains),
        reference_gains_source: if prepared.calibration.is_some() {
            GainsSource::Calibrated
        } else {
            GainsSource::Job
        },
        calibration: prepared.calibration.clone(),
        reference: contour_metrics(&verification.reference, &prepared.reference_run, cutting),
        ref_limit_exceedances: verification.reference_exceedances.clone(),
        oga: {
            let c = contour_metrics(&verification.oga, run, cutting);
            OgaMetrics {
                mean_abs_um: c.mean_abs_um,
                rms_um: c.rms_um,
                max_abs_um: c.max_abs_um,
                p95_abs_um: c.p95_abs_um,
                tracking_mean_um: c.tracking_mean_um,
                improvement_pct: verification.improvement_pct,
                violations: verification.violations.len(),
                violation_samples: verification.violations.iter().take(20).cloned().collect(),
                limit_exceedances: verification.oga_exceedances.clone(),
            }
        },
        search: SearchMetrics {
            case: o.case,
            preset: o.preset,
            searches_per_segment: o.members().len(),
            members: o.members().into_iter().flatten().collect(),
            tuned_axes: prepared.problem.tuned().to_vec(),
            evaluator: evaluator_kind(&prepared.problem),
            // As measured: setpoints given directly keep the chords whatever the option says.
            objective: if prepared.machine.reference.is_measured_against_path() {
                Objective::Path
            } else {
                Objective::Chords
            },
            approximation,
            horizon: o.horizon,
            receding_step: o.receding_step,
            steps: tally.steps as usize,
            combinations_per_step: prepared.problem.combinations(),
            scored_mean_per_step: tally.scored as f64 / tally.searched().max(1) as f64,
            discarded_total: tally.discarded,
            threads: rayon::current_num_threads(),
            elapsed_s: t_search,
        },
        restart,
        segments,
        dense,
        robustness,
        held_out,
        gain_activity: gain_activity
            .into_iter()
            .map(|(axis, a)| (axis.name().to_string(), a))
            .collect(),
        elapsed_s: BTreeMap::from([
            ("prepare".to_string(), t_prepare),
            ("search".to_string(), t_search),
            ("verify".to_string(), t_verify),
        ]),
    }
}

fn contour_metrics(summary: &ErrorSummary, run: &Run, cutting: &[bool]) -> ContourMetrics {
    ContourMetrics {
        mean_abs_um: summary.mean_abs_um,
        rms_um: summary.rms_um,
        max_abs_um: summary.max_abs_um,
        p95_abs_um: summary.p95_abs_um,
        tracking_mean_um: ErrorSummary::of(&run.errors.e_t, cutting).mean_abs_um,
    }
}

/// Points per IPO sample of the planned path that `ε_C` is measured against in `report.dense`.
pub const DENSE_POINTS_PER_SAMPLE: usize = oga_engine::contour::PATH_POINTS_PER_SAMPLE;

/// REF's and OGA's `ε_C` against the planned path itself; `None` for setpoints given directly.
pub(super) fn dense_metrics(
    spec: &JobSpec,
    prepared: &Prepared,
    oga: &Run,
) -> Result<Option<DenseMetrics>, FieldError> {
    let m = &prepared.machine;
    let Some(path) = spec.dense_path(&m.profile, DENSE_POINTS_PER_SAMPLE)? else {
        return Ok(None);
    };
    let dense = DenseReference::new(
        m.profile.table_height_mm,
        &m.tool,
        path,
        DENSE_POINTS_PER_SAMPLE,
        m.trajectory.len(),
    );
    let cutting = &m.trajectory.cutting;
    let summary =
        |run: &Run| ErrorSummary::of(&dense.contour_errors(&run.errors.cc, m.window), cutting);
    let (reference, oga_path) = (summary(&prepared.reference_run), summary(oga));
    // With the path as the objective, the headline is the path's; the polyline's figure follows.
    let chords = m.reference.is_measured_against_path().then(|| {
        let polyline =
            ReferencePath::new(m.profile.table_height_mm, &m.tool, &m.trajectory.setpoints);
        let mean = |run: &Run| {
            let errors: Vec<f64> = (run.errors.cc.iter().enumerate())
                .map(|(k, cc)| polyline.contour_error(cc, k, m.window))
                .collect();
            ErrorSummary::of(&errors, cutting).mean_abs_um
        };
        let (r, o) = (mean(&prepared.reference_run), mean(oga));
        ChordFigures {
            ref_mean_abs_um: r,
            oga_mean_abs_um: o,
            improvement_pct: improvement_pct(r, o),
        }
    });
    Ok(Some(DenseMetrics {
        points_per_sample: dense.per_sample(),
        chord_sag: ErrorSummary::of(&dense.chord_sag(), cutting),
        improvement_pct: improvement_pct(reference.mean_abs_um, oga_path.mean_abs_um),
        reference,
        oga: oga_path,
        chords,
    }))
}

/// The restart point of a job and the run held at it.
fn restart_metrics(prepared: &Prepared, verification: &Verification) -> RestartMetrics {
    let p = &prepared.problem;
    let gains = p.gains(&p.restart());
    let (held_mean_abs_um, held_improvement_pct) = if p.restart() == PerAxis::default() {
        (verification.reference.mean_abs_um, 0.0)
    } else {
        let cutting = &prepared.machine.trajectory.cutting;
        let held = prepared
            .machine
            .simulate_constant(gains)
            .contour_summary(cutting)
            .mean_abs_um;
        let r = verification.reference.mean_abs_um;
        (held, improvement_pct(r, held))
    };
    RestartMetrics {
        kind: p.options().restart,
        gains: p
            .tuned()
            .iter()
            .map(|&a| (a.name().to_string(), gains[a]))
            .collect(),
        calibration: prepared.restart_calibration.clone(),
        prepass: prepared.prepass.clone(),
        held_mean_abs_um,
        held_improvement_pct,
    }
}

/// The segments of a handed-over job, what happened at their boundaries, and their errors.
fn segment_metrics(
    prepared: &Prepared,
    results: &[SegmentResult],
    seams: &[SeamRepair],
    portfolio: &Portfolio,
    run: &Run,
) -> SegmentMetrics {
    let o = &prepared.problem.options();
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
            let choice = portfolio.choices.iter().find(|c| c.start == s.start);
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
                member: s.member,
                searches: choice.map_or(Vec::new(), |c| c.searches.clone()),
                safeguard: r.safeguard,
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
    let unkept: usize = portfolio.choices.iter().map(|c| c.searches.len() - 1).sum();
    SegmentMetrics {
        count: results.len() + unkept,
        steps_per_segment: o.segment_steps,
        warmup_steps: o.warmup_steps,
        reconcile: o.reconcile,
        independent_boundaries: count(Boundary::Independent),
        anchored_seams: count(Boundary::Anchored),
        anchor_steps: o.anchor_steps,
        inner_seams: count(Boundary::Inner),
        independent_share: independent as f64 / total.max(1) as f64,
        warmup_steps_searched: results.iter().map(|r| r.segment.warmup).sum(),
        seam_steps: seams.iter().map(|s| s.steps).sum(),
        safeguarded: results.iter().filter(|r| r.safeguard.is_some()).count(),
        fallbacks: results.iter().filter(|r| r.holds_reference()).count(),
        max_independent_residual_nm: seams
            .iter()
            .filter(|s| s.boundary == Boundary::Independent)
            .map(|s| s.residual_nm)
            .reduce(f64::max),
        max_anchored_residual_nm: seams
            .iter()
            .filter(|s| s.boundary == Boundary::Anchored)
            .map(|s| s.residual_nm)
            .reduce(f64::max),
        per_segment,
    }
}

/// The schedule as served by the API: units, sampling and one row per IPO sample.
pub fn schedule_doc(machine: &Machine, schedule: &Schedule) -> ScheduleDoc {
    let ts = machine.profile.ipo_period_s;
    ScheduleDoc {
        ipo_period_s: ts,
        axes: Axis::ALL.to_vec(),
        kp_unit: oga_api::wire::KP_UNIT.into(),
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

//! What a worker's result must say, checked against what the server knows: pure functions of
//! domain values (no SQL, no HTTP), so a second store backend shares them and tests need no
//! database. A worker holds a token, not the truth: the trust boundary (ARCHITECTURE.md,
//! "Trust boundary") is that the server stores a schedule only when these hold.
//!
//! - [`check_schedule`]: the schedule the server exports has the job's axes once each in axis
//!   order, one row per planned sample at `k·Ts`, an arc length that starts at 0 and never
//!   decreases, every gain finite and inside the profile's ranges (which the stability check
//!   keeps inside the stability bounds), and the server's own units.
//! - [`check_plan`]: a prepared trajectory is the server's own plan of the spec, bit for bit (the
//!   plan is a pure function of the spec).
//! - [`check_figures`]: the report's headline figures are those of the schedule simulated once
//!   more, by the server: REF and OGA mean |ε_C| and the improvement.

use oga_api::report::Report;
use oga_api::spec::JobSpec;
use oga_api::wire::{PreparedArtifact, ScheduleDoc, KP_UNIT};
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::contour::{improvement_pct, Window};
use oga_engine::drive::Gains;
use oga_engine::profile::{FieldError, MachineProfile};
use oga_engine::trajectory::{Machine, Trajectory};

/// Relative difference under which a re-simulated figure equals the reported one (the engine is
/// deterministic, so they are bit-identical when the worker ran this server's code).
pub const FIGURE_TOLERANCE: f64 = 1e-9;

/// Checks a schedule against the job's profile and planned trajectory (see the module docs);
/// errors name the field under `schedule`.
pub fn check_schedule(
    schedule: &ScheduleDoc,
    profile: &MachineProfile,
    trajectory: &Trajectory,
) -> Result<(), FieldError> {
    let at = |f: &str| format!("schedule.{f}");
    if schedule.axes != Axis::ALL {
        return Err(FieldError::new(
            at("axes"),
            "must list x, y, z, a, c once each, in that order",
        ));
    }
    if schedule.kp_unit != KP_UNIT {
        return Err(FieldError::new(
            at("kp_unit"),
            format!("must be the server's unit `{KP_UNIT}`"),
        ));
    }
    let ts = profile.ipo_period_s;
    if schedule.ipo_period_s != ts {
        return Err(FieldError::new(
            at("ipo_period_s"),
            format!("must be the profile's IPO period {ts} s"),
        ));
    }
    if schedule.rows.len() != trajectory.len() {
        return Err(FieldError::new(
            at("rows"),
            format!(
                "has {} rows for the {} planned samples",
                schedule.rows.len(),
                trajectory.len()
            ),
        ));
    }
    let mut last_s = 0.0;
    for (k, row) in schedule.rows.iter().enumerate() {
        let field = |f: &str| at(&format!("rows[{k}].{f}"));
        if row.t_s != k as f64 * ts {
            return Err(FieldError::new(field("t_s"), format!("must be {k}·Ts")));
        }
        let s_ok = row.s_mm.is_finite() && row.s_mm >= last_s && (k > 0 || row.s_mm == 0.0);
        if !s_ok {
            return Err(FieldError::new(
                field("s_mm"),
                "must start at 0 and never decrease",
            ));
        }
        last_s = row.s_mm;
        if row.gains.len() != Axis::ALL.len() {
            return Err(FieldError::new(field("gains"), "needs one [KP, KF] per axis"));
        }
        for (axis, &[kp, kf]) in Axis::ALL.iter().zip(&row.gains) {
            let p = &profile.axes[*axis];
            let inside = |v: f64, [lo, hi]: [f64; 2]| v.is_finite() && v >= lo && v <= hi;
            if !inside(kp, p.kp_range) || !inside(kf, p.kf_range) {
                return Err(FieldError::new(
                    field(&format!("gains.{}", axis.name())),
                    format!(
                        "KP {kp}, KF {kf} lie outside the profile's ranges KP {:?}, KF {:?}",
                        p.kp_range, p.kf_range
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The gains of every sample of a checked schedule.
pub fn schedule_gains(schedule: &ScheduleDoc) -> Vec<PerAxis<Gains>> {
    schedule
        .rows
        .iter()
        .map(|r| {
            PerAxis::from_fn(|a| {
                let [kp, kf] = r.gains[a.index()];
                Gains { kp, kf }
            })
        })
        .collect()
}

/// Checks that `delivered` is the server's own plan of `spec`, bit for bit; the error names the
/// first sample that differs.
pub fn check_plan(spec: &JobSpec, delivered: &Trajectory) -> Result<(), FieldError> {
    let profile = spec.validate()?;
    let planned = spec.prepare_trajectory(&profile)?;
    if planned.len() != delivered.len() {
        return Err(FieldError::new(
            "result.trajectory.setpoints",
            format!(
                "has {} samples; the job's tool path plans to {}",
                delivered.len(),
                planned.len()
            ),
        ));
    }
    let first = (0..planned.len()).find(|&k| {
        planned.setpoints[k] != delivered.setpoints[k]
            || planned.cutting[k] != delivered.cutting[k]
            || planned.programmed_feed_mm_s[k] != delivered.programmed_feed_mm_s[k]
    });
    match first {
        Some(k) => Err(FieldError::new(
            format!("result.trajectory.setpoints[{k}]"),
            "differs from the server's plan of the job's tool path",
        )),
        None => Ok(()),
    }
}

/// Simulates the schedule and `K*` once more and checks the report's REF, OGA and improvement
/// against them.
pub fn check_figures(
    spec: &JobSpec,
    prepared: &PreparedArtifact,
    schedule: &ScheduleDoc,
    report: &Report,
) -> Result<(), FieldError> {
    let profile = spec.validate()?;
    let tool = spec.tool(&profile)?;
    let window = Window {
        behind: spec.search.n_b,
        ahead: spec.search.horizon,
    };
    let machine = Machine::new(profile, tool, window, prepared.trajectory.clone());
    let cutting = &machine.trajectory.cutting;
    let reference = machine
        .simulate_constant(prepared.reference_gains)
        .contour_summary(cutting)
        .mean_abs_um;
    let gains = schedule_gains(schedule);
    let oga = machine
        .simulate(|k| gains[k.min(gains.len() - 1)])
        .contour_summary(cutting)
        .mean_abs_um;
    let figures = [
        ("report.ref.mean_abs_um", report.reference.mean_abs_um, reference),
        ("report.oga.mean_abs_um", report.oga.mean_abs_um, oga),
        (
            "report.oga.improvement_pct",
            report.oga.improvement_pct,
            improvement_pct(reference, oga),
        ),
    ];
    for (field, reported, simulated) in figures {
        let same = (reported - simulated).abs() <= FIGURE_TOLERANCE * simulated.abs().max(1e-12);
        if !same {
            return Err(FieldError::new(
                field,
                format!(
                    "is {reported}, the schedule simulated again by the server gives {simulated}"
                ),
            ));
        }
    }
    Ok(())
}

//! Identification of one feed drive's parameters from a recorded servo trace (docs/model.md §3).
//!
//! A machine's maker knows `J`, `B`, `Tc`, `T_load` and the velocity-loop settings; a workshop
//! does not, but its CNC records, per servo period, the position setpoint, the actual position
//! and the motor current. [`identify`] fits the parameters of the docs/model.md §3 model to such a
//! record by *output-error* least squares: every evaluation replays the recorded setpoints with
//! the gains that were active through the very simulator the search uses ([`replay`]), and the
//! residual is the difference between the replayed and the measured position and current. So a
//! fitted profile reproduces the trace by construction of the criterion, not by an approximate
//! regression model.
//!
//! - Starts: the base profile's values and, when the trace has a current, a linear regression
//!   of the measured current on motor acceleration, speed, `tanh(ω/ωs)` and a constant
//!   ([`regression`]). Each is fitted and the lower final cost kept.
//! - Fit: Levenberg–Marquardt on scaled parameters with forward-difference Jacobians
//!   ([`least_squares`]): first on the position alone, whose cost is smooth in `J` (the current
//!   sampled once per IPO period is not), then on position and current, each block weighted by
//!   its own RMS after a pass so that neither unit dominates.
//! - Uncertainty: a sandwich covariance at the optimum, robust to residuals correlated in time
//!   and by encoder count, gives a 95 % interval (±1.96 σ) per parameter; a direction the trace
//!   does not excite has no interval, and the fit says which parameter and why
//!   ([`AxisFit::warnings`]).

mod least_squares;
mod regression;

use crate::axis::Axis;
use crate::axis::Gains;
use crate::drive::{DriveParams, DriveSample};
use crate::error::FieldError;
use crate::profile::{AxisProfile, MachineProfile};
use serde::{Deserialize, Serialize};

/// A recorded run of one axis at the IPO period `Ts` of the profile it is fitted on.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisRecord {
    /// Position setpoints, axis unit (mm or rad), one per IPO sample; sample 0 at standstill.
    pub setpoints: Vec<f64>,
    /// Measured positions at the end of each sample, axis unit.
    pub positions: Vec<f64>,
    /// Measured motor currents at the end of each sample, A (torque-forming, positive for
    /// positive torque); `None` when the trace has no current.
    pub currents: Option<Vec<f64>>,
    /// Position-loop gains active during each sample.
    pub gains: Vec<Gains>,
}

impl AxisRecord {
    /// Number of IPO samples.
    pub fn len(&self) -> usize {
        self.setpoints.len()
    }

    /// True when the record has no samples.
    pub fn is_empty(&self) -> bool {
        self.setpoints.is_empty()
    }

    /// Number of velocity reversals of the setpoint (sign changes of its slope, ignoring
    /// standstill).
    pub fn reversals(&self) -> usize {
        let mut last = 0.0f64;
        let mut count = 0;
        for w in self.setpoints.windows(2) {
            let d = w[1] - w[0];
            if d.abs() < 1e-12 {
                continue;
            }
            if last != 0.0 && d.signum() != last.signum() {
                count += 1;
            }
            last = d;
        }
        count
    }
}

/// Largest first setpoint step, as a share of the record's largest, of a record that starts at
/// standstill.
pub const START_STEP_SHARE: f64 = 0.01;

/// Fewest IPO samples a record must have to be fitted (1.2 s at 6 ms).
pub const MIN_SAMPLES: usize = 200;

/// A fitted model parameter of one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Parameter {
    /// Inertia at the motor `J`, kg·m².
    InertiaKgM2,
    /// Viscous friction `B`, N·m·s/rad.
    ViscousNmsPerRad,
    /// Coulomb friction `Tc`, N·m.
    CoulombNm,
    /// Constant load torque `T_load`, N·m.
    LoadTorqueNm,
    /// Coulomb smoothing speed `ωs`, motor rad/s (a machine-wide field of the profile).
    CoulombSmoothingRadS,
    /// Velocity-loop gain `Kpv`, N·m·s/rad.
    VelocityKpNmsPerRad,
    /// Velocity-loop integral time `Tn`, s.
    VelocityTnS,
}

impl Parameter {
    /// The mechanical parameters, always fitted.
    pub const MECHANICS: [Parameter; 4] = [
        Parameter::InertiaKgM2,
        Parameter::ViscousNmsPerRad,
        Parameter::CoulombNm,
        Parameter::LoadTorqueNm,
    ];

    /// The profile field this parameter is (`inertia_kg_m2`, …).
    pub fn field(self) -> &'static str {
        match self {
            Parameter::InertiaKgM2 => "inertia_kg_m2",
            Parameter::ViscousNmsPerRad => "viscous_nms_per_rad",
            Parameter::CoulombNm => "coulomb_nm",
            Parameter::LoadTorqueNm => "load_torque_nm",
            Parameter::CoulombSmoothingRadS => "coulomb_smoothing_rad_s",
            Parameter::VelocityKpNmsPerRad => "velocity_kp_nms_per_rad",
            Parameter::VelocityTnS => "velocity_tn_s",
        }
    }

    /// The parameter's value for `axis` in `profile`.
    pub fn get(self, profile: &MachineProfile, axis: Axis) -> f64 {
        let p = &profile.axes[axis];
        match self {
            Parameter::InertiaKgM2 => p.inertia_kg_m2,
            Parameter::ViscousNmsPerRad => p.viscous_nms_per_rad,
            Parameter::CoulombNm => p.coulomb_nm,
            Parameter::LoadTorqueNm => p.load_torque_nm,
            Parameter::CoulombSmoothingRadS => profile.coulomb_smoothing_rad_s,
            Parameter::VelocityKpNmsPerRad => p.velocity_kp_nms_per_rad,
            Parameter::VelocityTnS => p.velocity_tn_s,
        }
    }

    /// Sets the parameter for `axis` in `profile` (the smoothing is machine-wide).
    pub fn set(self, profile: &mut MachineProfile, axis: Axis, value: f64) {
        let p = &mut profile.axes[axis];
        match self {
            Parameter::InertiaKgM2 => p.inertia_kg_m2 = value,
            Parameter::ViscousNmsPerRad => p.viscous_nms_per_rad = value,
            Parameter::CoulombNm => p.coulomb_nm = value,
            Parameter::LoadTorqueNm => p.load_torque_nm = value,
            Parameter::CoulombSmoothingRadS => profile.coulomb_smoothing_rad_s = value,
            Parameter::VelocityKpNmsPerRad => p.velocity_kp_nms_per_rad = value,
            Parameter::VelocityTnS => p.velocity_tn_s = value,
        }
    }

    /// Smallest admissible value: `J`, `ωs`, `Kpv`, `Tn` stay positive, friction non-negative,
    /// the load is free.
    fn lower_bound(self, typical: f64) -> f64 {
        match self {
            Parameter::ViscousNmsPerRad | Parameter::CoulombNm => 0.0,
            Parameter::LoadTorqueNm => f64::NEG_INFINITY,
            _ => 1e-3 * typical.abs().max(f64::MIN_POSITIVE),
        }
    }

    /// The size below which a value counts as small, in the parameter's unit: a load torque
    /// of 1 % of the nominal torque, a hundredth of a N·m of friction.
    fn scale_floor(self, p: &AxisProfile) -> f64 {
        match self {
            Parameter::LoadTorqueNm => 0.01 * p.torque_constant_nm_per_a * p.nominal_current_a,
            Parameter::ViscousNmsPerRad => 1e-4,
            Parameter::CoulombNm => 0.01,
            _ => f64::MIN_POSITIVE,
        }
    }

    /// What the trace must contain to determine this parameter, for the warning.
    fn excitation_hint(self) -> &'static str {
        match self {
            Parameter::InertiaKgM2 => "accelerations (moves that start and stop)",
            Parameter::ViscousNmsPerRad => "moves at several different speeds",
            Parameter::CoulombNm => "velocity reversals and a current column",
            Parameter::LoadTorqueNm => "a current column or standstills between moves",
            Parameter::CoulombSmoothingRadS => "slow reversals sampled with a current column",
            Parameter::VelocityKpNmsPerRad | Parameter::VelocityTnS => {
                "fast accelerations with a current column"
            }
        }
    }
}

/// Which parameters to fit besides the mechanics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IdentifyOptions {
    /// Also fit the Coulomb smoothing speed `ωs`.
    pub smoothing: bool,
    /// Also fit the velocity loop's `Kpv` and `Tn` (when the drive's settings are not known).
    pub velocity_loop: bool,
}

impl IdentifyOptions {
    /// The fitted parameters, in a fixed order.
    pub fn parameters(&self) -> Vec<Parameter> {
        let mut p = Parameter::MECHANICS.to_vec();
        if self.smoothing {
            p.push(Parameter::CoulombSmoothingRadS);
        }
        if self.velocity_loop {
            p.extend([Parameter::VelocityKpNmsPerRad, Parameter::VelocityTnS]);
        }
        p
    }
}

/// One fitted parameter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Estimate {
    pub parameter: Parameter,
    /// Fitted value, in the parameter's unit.
    pub value: f64,
    /// Standard error from the covariance at the optimum; `None` when the trace does not
    /// determine the parameter.
    pub std_error: Option<f64>,
    /// 95 % confidence interval (±1.96 σ, clipped to the admissible range); `None` as above.
    pub ci95: Option<[f64; 2]>,
    /// The value the fit started from.
    pub initial: f64,
}

/// Residuals of a replay against its record.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Residuals {
    /// RMS of simulated − measured position, axis unit (mm or rad).
    pub rms_position: f64,
    /// RMS of the measured tracking error (setpoint − position), axis unit: the scale the
    /// position residual is to be read against.
    pub rms_tracking_error: f64,
    /// RMS of simulated − measured current, A; `None` without a current column.
    pub rms_current_a: Option<f64>,
    /// RMS of the measured current, A.
    pub rms_measured_current_a: Option<f64>,
}

/// The result of fitting one axis.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisFit {
    pub axis: Axis,
    /// One per fitted parameter, in [`IdentifyOptions::parameters`] order.
    pub estimates: Vec<Estimate>,
    /// The base profile with the fitted values set.
    pub profile: MachineProfile,
    /// Residuals of the fitted profile's replay.
    pub residuals: Residuals,
    /// Levenberg–Marquardt iterations, over every pass and every start.
    pub iterations: usize,
    /// What the kept fit started from: `base profile` or `current regression`.
    pub start: &'static str,
    /// Parameters the trace does not determine, and other things the user should know.
    pub warnings: Vec<String>,
    /// The fitted profile's replay of the record.
    pub replay: Vec<DriveSample>,
}

/// A record that cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    #[error("the record's columns differ in length ({0})")]
    Lengths(String),
    #[error("the record has {0} samples at Ts; at least {MIN_SAMPLES} are needed")]
    TooShort(usize),
    #[error("sample {0}: {1} is not a finite number")]
    NotFinite(usize, &'static str),
    #[error("the axis does not move in the record (setpoint range {0:e})")]
    NoMotion(f64),
    #[error(
        "the record must start at standstill: the setpoint moves by {0:e} in the first sample"
    )]
    NotAtRest(f64),
    #[error("{0}")]
    Profile(#[from] FieldError),
}

/// Simulates `record`'s setpoints with its gains on `profile`'s `axis`, from rest at the first
/// setpoint: one [`DriveSample`] per sample.
pub fn replay(profile: &MachineProfile, axis: Axis, record: &AxisRecord) -> Vec<DriveSample> {
    let drive = DriveParams::new(profile, axis);
    let mut state = drive.at_rest(record.setpoints[0]);
    let mut out = vec![DriveSample::default(); record.len()];
    drive.run(&mut state, &record.setpoints, |k| record.gains[k], &mut out);
    out
}

/// Residuals of a replay against the record it replays.
pub fn residuals(record: &AxisRecord, replay: &[DriveSample]) -> Residuals {
    let rms = |it: &mut dyn Iterator<Item = f64>| {
        let (n, s) = it.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v * v));
        (s / n.max(1) as f64).sqrt()
    };
    Residuals {
        rms_position: rms(&mut replay
            .iter()
            .zip(&record.positions)
            .map(|(r, m)| r.position - m)),
        rms_tracking_error: rms(&mut record
            .setpoints
            .iter()
            .zip(&record.positions)
            .map(|(s, m)| s - m)),
        rms_current_a: record
            .currents
            .as_ref()
            .map(|c| rms(&mut replay.iter().zip(c).map(|(r, m)| r.current - m))),
        rms_measured_current_a: record
            .currents
            .as_ref()
            .map(|c| rms(&mut c.iter().copied())),
    }
}

/// Fits `options.parameters()` of `axis` to `record`, starting from `base` (docs/model.md §3 model).
pub fn identify(
    base: &MachineProfile,
    axis: Axis,
    record: &AxisRecord,
    options: IdentifyOptions,
) -> Result<AxisFit, IdentifyError> {
    check(record)?;
    base.validate()?;
    let parameters = options.parameters();
    let base_values: Vec<f64> = parameters.iter().map(|p| p.get(base, axis)).collect();
    let mut starts = vec![("base profile", base_values.clone())];
    if let Some(guess) = regression::initial_guess(base, axis, record, &parameters) {
        starts.push(("current regression", guess));
    }
    // Output error is not convex: fit from every start and keep the lowest final cost, measured
    // with the first pass's weights so that the fits compare.
    let judge = least_squares::Problem::new(base, axis, record, &parameters);
    let mut iterations = 0;
    let (start, initial, solution) = starts
        .into_iter()
        .map(|(name, v)| {
            let solution = least_squares::Problem::new(base, axis, record, &parameters).solve(&v);
            iterations += solution.iterations;
            let cost = judge.cost(&solution.values);
            (name, v, solution, cost)
        })
        .min_by(|a, b| a.3.total_cmp(&b.3))
        .map(|(name, v, solution, _)| (name, v, solution))
        .expect("at least the base start");
    let mut profile = base.clone();
    for (p, &v) in parameters.iter().zip(&solution.values) {
        p.set(&mut profile, axis, v);
    }
    let replay = replay(&profile, axis, record);
    let residuals = residuals(record, &replay);

    let estimates: Vec<Estimate> = parameters
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let value = solution.values[i];
            let std_error = solution.std_errors[i];
            let lower = p.lower_bound(base_values[i]);
            Estimate {
                parameter: p,
                value,
                std_error,
                ci95: std_error.map(|s| [(value - 1.96 * s).max(lower), value + 1.96 * s]),
                initial: initial[i],
            }
        })
        .collect();
    let warnings = warnings(record, &base.axes[axis], &estimates, &solution.correlated);
    Ok(AxisFit {
        axis,
        estimates,
        profile,
        residuals,
        iterations,
        start,
        warnings,
        replay,
    })
}

/// Largest relative 95 % half-width for a parameter to count as determined by the trace.
pub const MAX_RELATIVE_CI: f64 = 0.25;

fn warnings(
    record: &AxisRecord,
    axis: &AxisProfile,
    estimates: &[Estimate],
    correlated: &[(usize, usize)],
) -> Vec<String> {
    let mut w = Vec::new();
    if record.currents.is_none() {
        w.push(
            "the trace has no current column: fitted to the position alone, so friction and \
             load are weakly determined"
                .to_string(),
        );
    }
    if record.reversals() == 0 {
        w.push(
            "the setpoint never reverses: Coulomb friction is told apart from the load torque only \
             by the standstills"
                .to_string(),
        );
    }
    for e in estimates {
        let scale = e.value.abs().max(e.parameter.scale_floor(axis));
        match e.std_error {
            None => w.push(format!(
                "{} is not determined by this trace (no interval); it needs {}",
                e.parameter.field(),
                e.parameter.excitation_hint()
            )),
            Some(s) if 1.96 * s > MAX_RELATIVE_CI * scale => w.push(format!(
                "{} is weakly determined (95 % interval ±{:.0} % of the value); it needs {}",
                e.parameter.field(),
                100.0 * 1.96 * s / scale,
                e.parameter.excitation_hint()
            )),
            Some(_) => {}
        }
    }
    for &(i, j) in correlated {
        w.push(format!(
            "{} and {} are strongly correlated in this trace (|ρ| > {}): only their combination \
             is well determined",
            estimates[i].parameter.field(),
            estimates[j].parameter.field(),
            least_squares::MAX_CORRELATION
        ));
    }
    w
}

fn check(record: &AxisRecord) -> Result<(), IdentifyError> {
    let n = record.len();
    let lengths = [
        ("positions", record.positions.len()),
        ("gains", record.gains.len()),
        ("currents", record.currents.as_ref().map_or(n, Vec::len)),
    ];
    if let Some((name, len)) = lengths.iter().find(|(_, len)| *len != n) {
        return Err(IdentifyError::Lengths(format!(
            "{n} setpoints but {len} {name}"
        )));
    }
    if n < MIN_SAMPLES {
        return Err(IdentifyError::TooShort(n));
    }
    for k in 0..n {
        let values = [
            ("setpoint", record.setpoints[k]),
            ("position", record.positions[k]),
            ("kp", record.gains[k].kp),
            ("kf", record.gains[k].kf),
            ("current", record.currents.as_ref().map_or(0.0, |c| c[k])),
        ];
        if let Some((name, _)) = values.iter().find(|(_, v)| !v.is_finite()) {
            return Err(IdentifyError::NotFinite(k, name));
        }
    }
    let (lo, hi) = record
        .setpoints
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if hi - lo < 1e-9 {
        return Err(IdentifyError::NoMotion(hi - lo));
    }
    // The replay starts at rest at the first setpoint: the record must start before the motion
    // (a jerk-limited start moves a little in its first sample; a running axis moves a lot).
    let largest = record
        .setpoints
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    let first = (record.setpoints[1] - record.setpoints[0]).abs();
    if first > START_STEP_SHARE * largest {
        return Err(IdentifyError::NotAtRest(first));
    }
    Ok(())
}

#[cfg(test)]
mod tests;

//! Machine profile: every per-axis parameter of the feed-drive model (docs/model.md §3) as data.
//!
//! A profile is a file the user can write (JSON or TOML); [`MachineProfile::validate`] rejects
//! non-finite, non-positive or inconsistent values and names the offending field. The stability of
//! the KP ranges (docs/model.md §4) is checked by [`crate::stability::check_ranges`], which the
//! calibration calls before anything is simulated.

use crate::axis::{Axis, Gains, PerAxis};
use crate::error::FieldError;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Name of the built-in profile.
pub const MIKRON_UCP710: &str = "mikron-ucp710";

/// How motor rotation maps to axis motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Transmission {
    /// Ball-screw lead of a linear axis, mm per motor revolution.
    LeadMm(f64),
    /// Gear ratio of a rotary axis, motor revolutions per axis revolution (90 for 1:90).
    GearRatio(f64),
}

/// Parameters of one feed drive. Units: "unit" is mm for linear axes and rad for rotary axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisProfile {
    /// Ball-screw lead or gear ratio.
    pub transmission: Transmission,
    /// Inertia seen at the motor shaft, kg·m².
    pub inertia_kg_m2: f64,
    /// Viscous friction at the motor, N·m·s/rad.
    pub viscous_nms_per_rad: f64,
    /// Coulomb friction torque at the motor, N·m (smoothed by `tanh(ω/ωs)`).
    pub coulomb_nm: f64,
    /// Constant load torque at the motor (gravity on Z), N·m.
    pub load_torque_nm: f64,
    /// Motor torque constant `kT`, N·m/A.
    pub torque_constant_nm_per_a: f64,
    /// Nominal motor current `I_n`, A (the current-change limit is `k0·I_n`).
    pub nominal_current_a: f64,
    /// Current clamp `I_max`, A.
    pub max_current_a: f64,
    /// Velocity-loop proportional gain `Kpv`, N·m·s/rad.
    pub velocity_kp_nms_per_rad: f64,
    /// Velocity-loop integral time `Tn`, s.
    pub velocity_tn_s: f64,
    /// Velocity limit `V_max`, unit/s.
    pub v_max: f64,
    /// Acceleration limit `A_max`, unit/s².
    pub a_max: f64,
    /// Jerk limit `J_max`, unit/s³.
    pub j_max: f64,
    /// Admissible `KP` range `[min, max]`, (m/min)/mm or (rad/min)/mrad (Eq. 20).
    pub kp_range: [f64; 2],
    /// Admissible `KF` range `[min, max]`, dimensionless (Eq. 20).
    pub kf_range: [f64; 2],
    /// Gains the CNC uses when this axis is not tuned and the job names none.
    pub default_gains: Gains,
}

impl AxisProfile {
    /// Motor rad per axis unit: `2π/lead` (rad/mm) or the gear ratio (rad/rad).
    pub fn motor_rad_per_unit(&self) -> f64 {
        match self.transmission {
            Transmission::LeadMm(lead) => 2.0 * PI / lead,
            Transmission::GearRatio(ratio) => ratio,
        }
    }

    fn validate(&self, axis: Axis) -> Result<(), FieldError> {
        match (self.transmission, axis.is_rotary()) {
            (Transmission::LeadMm(v), false) => plausible("transmission", v, [0.1, 1e3])?,
            (Transmission::GearRatio(v), true) => plausible("transmission", v, [0.1, 1e4])?,
            (Transmission::LeadMm(_), true) => {
                return Err(FieldError::new(
                    "transmission",
                    "a rotary axis needs `gear_ratio`, not `lead_mm`",
                ))
            }
            (Transmission::GearRatio(_), false) => {
                return Err(FieldError::new(
                    "transmission",
                    "a linear axis needs `lead_mm`, not `gear_ratio`",
                ))
            }
        }
        plausible("inertia_kg_m2", self.inertia_kg_m2, [1e-6, 10.0])?;
        non_negative("viscous_nms_per_rad", self.viscous_nms_per_rad)?;
        plausible("viscous_nms_per_rad", self.viscous_nms_per_rad, [0.0, 1e3])?;
        non_negative("coulomb_nm", self.coulomb_nm)?;
        plausible("coulomb_nm", self.coulomb_nm, [0.0, 1e3])?;
        plausible("load_torque_nm", self.load_torque_nm, [-1e4, 1e4])?;
        plausible(
            "torque_constant_nm_per_a",
            self.torque_constant_nm_per_a,
            [0.01, 100.0],
        )?;
        plausible("nominal_current_a", self.nominal_current_a, [0.01, 2e3])?;
        plausible("max_current_a", self.max_current_a, [0.01, 2e3])?;
        if self.max_current_a < self.nominal_current_a {
            return Err(FieldError::new(
                "max_current_a",
                format!(
                    "must be at least nominal_current_a ({} A), got {} A",
                    self.nominal_current_a, self.max_current_a
                ),
            ));
        }
        let hold = self.load_torque_nm.abs() / self.torque_constant_nm_per_a;
        if hold >= self.max_current_a {
            return Err(FieldError::new(
                "load_torque_nm",
                format!("holding the load needs {hold:.3} A, beyond max_current_a"),
            ));
        }
        plausible(
            "velocity_kp_nms_per_rad",
            self.velocity_kp_nms_per_rad,
            [1e-4, 1e4],
        )?;
        plausible("velocity_tn_s", self.velocity_tn_s, [1e-5, 10.0])?;
        let [v, a, j] = if axis.is_rotary() {
            PLAUSIBLE_ROTARY_LIMITS
        } else {
            PLAUSIBLE_LINEAR_LIMITS
        };
        plausible("v_max", self.v_max, v)?;
        plausible("a_max", self.a_max, a)?;
        plausible("j_max", self.j_max, j)?;
        range("kp_range", self.kp_range, true)?;
        range("kf_range", self.kf_range, false)?;
        self.default_gains
            .validate_in(self.kp_range, self.kf_range)
            .map_err(|e| e.within("default_gains"))
    }
}

/// A five-axis table-table A/C machine: loop periods, kinematics and the five feed drives.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineProfile {
    /// Profile name, shown in reports.
    pub name: String,
    /// Interpolation (IPO) period `Ts`, s. One OGA step is one IPO sample.
    pub ipo_period_s: f64,
    /// Position-loop period `Tp`, s; `Ts` must be a whole multiple of it.
    pub position_period_s: f64,
    /// Velocity- and current-loop period `Tv`, s; `Tp` must be a whole multiple of it.
    pub velocity_period_s: f64,
    /// Current-loop lag time constant `τi`, s.
    pub current_lag_s: f64,
    /// Current-loop transport delay in velocity-loop cycles (1.5 in docs/model.md §3); 0 … 4.
    pub current_delay_cycles: f64,
    /// Coulomb friction smoothing speed `ωs`, motor rad/s.
    pub coulomb_smoothing_rad_s: f64,
    /// Height `h_A` of the table face above the A axis, mm (docs/model.md §5).
    pub table_height_mm: f64,
    /// The five drives.
    pub axes: PerAxis<AxisProfile>,
    /// Where the machine stands before a program, `[X, Y, Z, A, C]` in mm and rad: a program
    /// whose first move leaves axes out starts them here. Absent: the machine zero.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub home: Option<crate::kinematics::Joints>,
}

impl MachineProfile {
    /// The built-in `mikron-ucp710` profile (docs/model.md §3 table).
    pub fn mikron_ucp710() -> Self {
        let two_pi = 2.0 * PI;
        let rpm = two_pi / 60.0;
        let m_min = 1000.0 / 60.0; // mm/s per m/min
        let linear =
            |inertia, coulomb, load, kpv, a_max_m_s2: f64, j_max_m_s3: f64, kp_max, kf_max| {
                AxisProfile {
                    transmission: Transmission::LeadMm(10.0),
                    inertia_kg_m2: inertia,
                    viscous_nms_per_rad: 0.005,
                    coulomb_nm: coulomb,
                    load_torque_nm: load,
                    torque_constant_nm_per_a: 1.34,
                    nominal_current_a: 11.0,
                    max_current_a: 48.0,
                    velocity_kp_nms_per_rad: kpv,
                    velocity_tn_s: 0.005,
                    v_max: 30.0 * m_min,
                    a_max: a_max_m_s2 * 1000.0,
                    j_max: j_max_m_s3 * 1000.0,
                    kp_range: [0.9, kp_max],
                    kf_range: [0.0, kf_max],
                    default_gains: Gains { kp: 1.2, kf: 0.9 },
                }
            };
        let mut z = linear(0.0089, 0.8, 5.2, 3.6, 2.1, 50.0, 2.7, 1.95);
        z.default_gains = Gains { kp: 1.8, kf: 0.8 };
        MachineProfile {
            name: MIKRON_UCP710.to_string(),
            ipo_period_s: 0.006,
            position_period_s: 0.002,
            velocity_period_s: 125e-6,
            current_lag_s: 0.0005,
            current_delay_cycles: 1.5,
            coulomb_smoothing_rad_s: 2.0,
            table_height_mm: 120.0,
            axes: PerAxis {
                x: linear(0.0098, 1.0, 0.0, 6.0, 2.5, 5.0, 3.4, 1.08),
                y: linear(0.0105, 1.2, 0.0, 6.45, 3.0, 5.0, 3.4, 1.08),
                z,
                a: AxisProfile {
                    transmission: Transmission::GearRatio(90.0),
                    inertia_kg_m2: 0.0114,
                    viscous_nms_per_rad: 0.004,
                    coulomb_nm: 1.5,
                    load_torque_nm: 0.0,
                    torque_constant_nm_per_a: 1.34,
                    nominal_current_a: 11.0,
                    max_current_a: 48.0,
                    velocity_kp_nms_per_rad: 4.6,
                    velocity_tn_s: 0.005,
                    v_max: 15.0 * rpm,
                    a_max: 0.83 * two_pi,
                    j_max: 5.0 * two_pi,
                    kp_range: [0.9, 2.7],
                    kf_range: [0.0, 1.52],
                    default_gains: Gains { kp: 1.0, kf: 0.9 },
                },
                c: AxisProfile {
                    transmission: Transmission::GearRatio(72.0),
                    inertia_kg_m2: 0.0034,
                    viscous_nms_per_rad: 0.002,
                    coulomb_nm: 0.5,
                    load_torque_nm: 0.0,
                    torque_constant_nm_per_a: 1.34,
                    nominal_current_a: 6.0,
                    max_current_a: 25.0,
                    velocity_kp_nms_per_rad: 1.9,
                    velocity_tn_s: 0.005,
                    v_max: 20.0 * rpm,
                    a_max: 1.2 * two_pi,
                    j_max: 10.0 * two_pi,
                    kp_range: [0.9, 2.7],
                    kf_range: [0.0, 1.52],
                    default_gains: Gains { kp: 1.0, kf: 0.9 },
                },
            },
            home: None,
        }
    }

    /// The home position ([`MachineProfile::home`], the machine zero when absent).
    pub fn home(&self) -> crate::kinematics::Joints {
        self.home.unwrap_or([0.0; 5])
    }

    /// A built-in profile by name.
    pub fn builtin(name: &str) -> Option<Self> {
        (name == MIKRON_UCP710).then(Self::mikron_ucp710)
    }

    /// Parses and validates a profile from JSON text.
    pub fn from_json_str(text: &str) -> Result<Self, FieldError> {
        let profile: MachineProfile = serde_json::from_str(text)
            .map_err(|e| FieldError::new("profile", format!("invalid JSON profile: {e}")))?;
        profile.validate()?;
        Ok(profile)
    }

    /// Parses and validates a profile from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, FieldError> {
        let profile: MachineProfile = toml::from_str(text)
            .map_err(|e| FieldError::new("profile", format!("invalid TOML profile: {e}")))?;
        profile.validate()?;
        Ok(profile)
    }

    /// Tool-tip feed of rapid moves (`G0`, APT `RAPID`), mm/min: the fastest linear axis's
    /// velocity limit. The planner holds every axis's limits on it, as a CNC's rapid traverse
    /// does.
    pub fn rapid_feed_mm_min(&self) -> f64 {
        [Axis::X, Axis::Y, Axis::Z]
            .iter()
            .map(|&a| self.axes[a].v_max * 60.0)
            .fold(0.0, f64::max)
    }

    /// Number of position-loop cycles per IPO sample (3 by default).
    pub fn position_cycles_per_ipo(&self) -> usize {
        (self.ipo_period_s / self.position_period_s).round() as usize
    }

    /// Number of velocity-loop cycles per position-loop cycle (16 by default).
    pub fn velocity_cycles_per_position(&self) -> usize {
        (self.position_period_s / self.velocity_period_s).round() as usize
    }

    /// Checks every value for finiteness, sign and consistency; the error names the field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.name.trim().is_empty() {
            return Err(FieldError::new("name", "must not be empty"));
        }
        plausible("ipo_period_s", self.ipo_period_s, [1e-4, 0.1])?;
        plausible("position_period_s", self.position_period_s, [1e-5, 0.1])?;
        plausible("velocity_period_s", self.velocity_period_s, [1e-6, 0.01])?;
        divides(
            "position_period_s",
            self.position_period_s,
            self.ipo_period_s,
        )?;
        divides(
            "velocity_period_s",
            self.velocity_period_s,
            self.position_period_s,
        )?;
        if self.ipo_period_s > 0.1 || self.velocity_period_s < 1e-6 {
            return Err(FieldError::new(
                "ipo_period_s",
                "loop periods must lie between 1 µs (velocity) and 100 ms (IPO)",
            ));
        }
        plausible("current_lag_s", self.current_lag_s, [1e-6, 0.1])?;
        finite("current_delay_cycles", self.current_delay_cycles)?;
        if !(0.0..=4.0).contains(&self.current_delay_cycles) {
            return Err(FieldError::new(
                "current_delay_cycles",
                format!("must lie in [0, 4], got {}", self.current_delay_cycles),
            ));
        }
        plausible(
            "coulomb_smoothing_rad_s",
            self.coulomb_smoothing_rad_s,
            [1e-3, 1e4],
        )?;
        finite("table_height_mm", self.table_height_mm)?;
        if let Some(home) = &self.home {
            if let Some(v) = home
                .iter()
                .find(|v| !v.is_finite() || v.abs() > crate::axis::MAX_COORDINATE_MM)
            {
                return Err(FieldError::new(
                    "home",
                    format!(
                        "values must be finite within ±{}, got {v}",
                        crate::axis::MAX_COORDINATE_MM
                    ),
                ));
            }
        }
        for (axis, p) in self.axes.iter() {
            p.validate(axis)
                .map_err(|e| e.within(&format!("axes.{}", axis.name())))?;
        }
        Ok(())
    }
}

fn finite(field: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

/// What a machine tool's linear feed drive can have: `V_max` 0.1 mm/s … 20 m/s, `A_max`
/// 1 mm/s² … 1 000 m/s², `J_max` 10 mm/s³ … 10⁶ m/s³ (beyond them a value is a typo or a unit
/// error, and the simulation would not mean anything).
const PLAUSIBLE_LINEAR_LIMITS: [[f64; 2]; 3] = [[0.1, 2e4], [1.0, 1e6], [10.0, 1e9]];

/// The same for a rotary axis, in rad/s, rad/s², rad/s³.
const PLAUSIBLE_ROTARY_LIMITS: [[f64; 2]; 3] = [[1e-3, 1e3], [1e-3, 1e5], [1e-2, 1e8]];

/// Refuses a value that is not finite or lies outside the physically plausible `[lo, hi]`.
fn plausible(field: &str, v: f64, [lo, hi]: [f64; 2]) -> Result<(), FieldError> {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("{v} lies outside the physically plausible range {lo} … {hi}"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), FieldError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must not be negative, got {v}"),
        ))
    }
}

/// Checks that the period `short` divides `long` a whole number of times.
fn divides(field: &str, short: f64, long: f64) -> Result<(), FieldError> {
    let n = long / short;
    if n.round() >= 1.0 && (n - n.round()).abs() < 1e-9 {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("{short} s must divide {long} s a whole number of times"),
        ))
    }
}

fn range(field: &str, r: [f64; 2], strictly_positive: bool) -> Result<(), FieldError> {
    finite(field, r[0])?;
    finite(field, r[1])?;
    if strictly_positive && r[0] <= 0.0 {
        return Err(FieldError::new(
            field,
            format!("lower end must be positive, got {}", r[0]),
        ));
    }
    if !strictly_positive && r[0] < 0.0 {
        return Err(FieldError::new(
            field,
            format!("lower end must not be negative, got {}", r[0]),
        ));
    }
    if r[0] > r[1] {
        return Err(FieldError::new(
            field,
            format!("range is not ordered: [{}, {}]", r[0], r[1]),
        ));
    }
    Ok(())
}

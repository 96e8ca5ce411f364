//! Gain and phase margins of the linearised position loop (docs/model.md §4, Eq. 17).
//!
//! With `s = jω`: `Gi = e^(−d·Tv·s)/(1+τi·s)`, `P = 1/(J·s+B)`, `Cv = Kpv·(1+1/(Tn·s))`,
//! `Lv = Cv·Gi·P`, `Tvel = Lv/(1+Lv)`, `Lp = Kv·Tvel·e^(−Tp·s)/s`. The margins come from a
//! logarithmic frequency sweep with the unwrapped phase, refined by bisection at each crossing.

use crate::axis::{Axis, PerAxis};
use crate::error::FieldError;
use crate::kv_from_kp;
use crate::profile::MachineProfile;
use nalgebra::Complex;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Smallest admissible gain margin, dB (Eq. 17).
pub const MIN_GAIN_MARGIN_DB: f64 = 15.0;
/// Smallest admissible phase margin, degrees (Eq. 17).
pub const MIN_PHASE_MARGIN_DEG: f64 = 70.0;

/// Gain and phase margin of one position loop.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Margins {
    /// Gain margin, dB, at the first −180° phase crossing (infinite if there is none).
    pub gain_margin_db: f64,
    /// Phase margin, degrees, at the first unit-gain crossing (180 if there is none).
    pub phase_margin_deg: f64,
}

impl Margins {
    /// Whether the margins meet Eq. 17.
    pub fn admissible(&self) -> bool {
        self.gain_margin_db >= MIN_GAIN_MARGIN_DB && self.phase_margin_deg >= MIN_PHASE_MARGIN_DEG
    }
}

/// The linearised loop of one axis.
#[derive(Clone, Copy, Debug)]
pub struct PositionLoop {
    inertia: f64,
    viscous: f64,
    kpv: f64,
    tn: f64,
    tau_i: f64,
    current_delay: f64,
    tp: f64,
}

impl PositionLoop {
    pub fn new(profile: &MachineProfile, axis: Axis) -> Self {
        let p = &profile.axes[axis];
        PositionLoop {
            inertia: p.inertia_kg_m2,
            viscous: p.viscous_nms_per_rad,
            kpv: p.velocity_kp_nms_per_rad,
            tn: p.velocity_tn_s,
            tau_i: profile.current_lag_s,
            current_delay: profile.current_delay_cycles * profile.velocity_period_s,
            tp: profile.position_period_s,
        }
    }

    /// `Lp(jω) / Kv`: the open loop for a unit loop gain.
    fn open_loop_per_kv(&self, w: f64) -> Complex<f64> {
        let s = Complex::new(0.0, w);
        let delay = |t: f64| Complex::from_polar(1.0, -w * t);
        let gi = delay(self.current_delay) / (1.0 + self.tau_i * s);
        let plant = 1.0 / (self.inertia * s + self.viscous);
        let cv = self.kpv * (1.0 + 1.0 / (self.tn * s));
        let lv = cv * gi * plant;
        let t_vel = lv / (1.0 + lv);
        t_vel * delay(self.tp) / s
    }

    /// Margins of the loop with position gain `kp` ((m/min)/mm or (rad/min)/mrad).
    pub fn margins(&self, kp: f64) -> Margins {
        let kv = kv_from_kp(kp);
        let gain = |w: f64| kv * self.open_loop_per_kv(w).norm();
        // Sweep upwards from well below the loop bandwidth; the phase is unwrapped along it.
        let (w_lo, w_hi, n) = (0.1_f64, 1.0e6_f64, 4000);
        let ratio = (w_hi / w_lo).powf(1.0 / n as f64);
        let mut phase_unwrapped = Vec::with_capacity(n + 1);
        let mut ws = Vec::with_capacity(n + 1);
        let mut prev_raw = self.open_loop_per_kv(w_lo).arg();
        let mut offset = 0.0;
        for i in 0..=n {
            let w = w_lo * ratio.powi(i as i32);
            let raw = self.open_loop_per_kv(w).arg();
            if i > 0 {
                let jump = raw - prev_raw;
                if jump > PI {
                    offset -= 2.0 * PI;
                } else if jump < -PI {
                    offset += 2.0 * PI;
                }
            }
            prev_raw = raw;
            ws.push(w);
            phase_unwrapped.push(raw + offset);
        }
        let unwrapped_at = |w: f64, near: usize| {
            // Unwrap a refined point against its neighbour on the sweep.
            let raw = self.open_loop_per_kv(w).arg();
            let reference = phase_unwrapped[near];
            raw + 2.0 * PI * ((reference - raw) / (2.0 * PI)).round()
        };

        let gain_margin_db = match (1..ws.len()).find(|&i| phase_unwrapped[i] <= -PI) {
            None => f64::INFINITY,
            Some(i) => {
                let w180 = bisect(ws[i - 1], ws[i], |w| unwrapped_at(w, i) + PI);
                -20.0 * gain(w180).log10()
            }
        };
        let phase_margin_deg = match (1..ws.len()).find(|&i| gain(ws[i]) <= 1.0) {
            None => 180.0,
            Some(i) => {
                if gain(ws[i - 1]) <= 1.0 {
                    // Gain below one from the start of the sweep: no crossing in range.
                    180.0
                } else {
                    let wc = bisect(ws[i - 1], ws[i], |w| gain(w) - 1.0);
                    180.0 + unwrapped_at(wc, i).to_degrees()
                }
            }
        };
        Margins {
            gain_margin_db,
            phase_margin_deg,
        }
    }

    /// Largest `KP` whose margins meet Eq. 17 (margins shrink monotonically as `KP` grows).
    pub fn max_admissible_kp(&self) -> f64 {
        let (mut lo, mut hi) = (1e-3, 50.0);
        if !self.margins(lo).admissible() {
            return 0.0;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.margins(mid).admissible() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

/// Bisection for a sign change of `f` on `[a, b]`.
fn bisect(mut a: f64, mut b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let fa = f(a);
    for _ in 0..80 {
        let m = 0.5 * (a + b);
        if (f(m) > 0.0) == (fa > 0.0) {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// Stability of one axis: margins at both ends of its KP range and its stable-admissible bound.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisStability {
    /// Margins at the lower end of the KP range.
    pub at_kp_min: Margins,
    /// Margins at the upper end of the KP range.
    pub at_kp_max: Margins,
    /// Largest stable-admissible KP, (m/min)/mm or (rad/min)/mrad.
    pub kp_max: f64,
    /// The profile's KP range.
    pub kp_range: [f64; 2],
}

/// Stability of every axis of a profile.
pub fn analyse(profile: &MachineProfile) -> PerAxis<AxisStability> {
    PerAxis::from_fn(|axis| {
        let lp = PositionLoop::new(profile, axis);
        let range = profile.axes[axis].kp_range;
        AxisStability {
            at_kp_min: lp.margins(range[0]),
            at_kp_max: lp.margins(range[1]),
            kp_max: lp.max_admissible_kp(),
            kp_range: range,
        }
    })
}

/// Refuses a profile whose KP range of `axes` reaches beyond the stability bound (docs/model.md §9.1).
pub fn check_ranges(profile: &MachineProfile, axes: &[Axis]) -> Result<(), FieldError> {
    for &axis in axes {
        let bound = PositionLoop::new(profile, axis).max_admissible_kp();
        let top = profile.axes[axis].kp_range[1];
        if top > bound {
            return Err(FieldError::new(
                format!("axes.{}.kp_range", axis.name()),
                format!(
                    "axis {axis}: KP {top} exceeds the stable-admissible bound {bound:.3} \
                     (GM ≥ {MIN_GAIN_MARGIN_DB} dB, PM ≥ {MIN_PHASE_MARGIN_DEG}°)"
                ),
            ));
        }
    }
    Ok(())
}

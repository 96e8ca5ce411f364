//! Feed-drive simulator of one axis (docs/model.md §3).
//!
//! The cascade runs at three rates: the IPO setpoint arrives every `Ts`; the position loop
//! (P + velocity feed-forward) runs every `Tp` on a linearly interpolated setpoint and its output
//! takes effect one `Tp` later; the velocity PI, the current loop and the mechanics run every `Tv`.
//! Axes are independent: an axis's response depends only on its own setpoints and gains, which is
//! what lets the search evaluate combinations exactly from per-axis responses (docs/model.md §8).
//!
//! The whole state of a drive is the small `Copy` struct [`DriveState`], so any instant can be
//! captured, serialised and resumed bit for bit.

use crate::axis::{Axis, Gains};
use crate::kv_from_kp;
use crate::profile::MachineProfile;
use serde::{Deserialize, Serialize};

/// Maximum current-loop transport delay, in velocity-loop cycles, that the state can hold.
const MAX_DELAY_CYCLES: usize = 4;

/// Precomputed constants of one drive; immutable configuration of the simulator.
#[derive(Clone, Copy, Debug)]
pub struct DriveParams {
    /// Motor rad per axis unit (mm or rad).
    c: f64,
    inv_c: f64,
    inv_inertia: f64,
    viscous: f64,
    coulomb: f64,
    inv_omega_s: f64,
    load: f64,
    kt: f64,
    /// Velocity PI proportional gain in A·s/rad (`Kpv / kT`).
    kpv: f64,
    /// Velocity PI integral gain in A/rad (`Kpv / (kT · Tn)`).
    kiv: f64,
    i_max: f64,
    /// Exact discretisation of the first-order current lag: `1 − exp(−Tv/τi)`.
    lag_alpha: f64,
    delay_whole: usize,
    delay_frac: f64,
    ts: f64,
    tv: f64,
    position_cycles: usize,
    velocity_cycles: usize,
    mech_substeps: usize,
    /// How far the position loop samples the setpoint ahead of the nominal instant, in position
    /// cycles (0 by default; see [`DriveParams::with_setpoint_lead`]).
    lead_position_cycles: f64,
}

impl DriveParams {
    /// Drive constants of `axis` of a validated profile.
    pub fn new(profile: &MachineProfile, axis: Axis) -> Self {
        let p = &profile.axes[axis];
        let c = p.motor_rad_per_unit();
        let kpv = p.velocity_kp_nms_per_rad / p.torque_constant_nm_per_a;
        let delay = profile.current_delay_cycles;
        DriveParams {
            c,
            inv_c: 1.0 / c,
            inv_inertia: 1.0 / p.inertia_kg_m2,
            viscous: p.viscous_nms_per_rad,
            coulomb: p.coulomb_nm,
            inv_omega_s: 1.0 / profile.coulomb_smoothing_rad_s,
            load: p.load_torque_nm,
            kt: p.torque_constant_nm_per_a,
            kpv,
            kiv: kpv / p.velocity_tn_s,
            i_max: p.max_current_a,
            lag_alpha: 1.0 - (-profile.velocity_period_s / profile.current_lag_s).exp(),
            delay_whole: delay.floor() as usize,
            delay_frac: delay - delay.floor(),
            ts: profile.ipo_period_s,
            tv: profile.velocity_period_s,
            position_cycles: profile.position_cycles_per_ipo(),
            velocity_cycles: profile.velocity_cycles_per_position(),
            mech_substeps: 1,
            lead_position_cycles: 0.0,
        }
    }

    /// Samples the interpolated setpoint `cycles` velocity-loop cycles `Tv` early (late when
    /// negative), extrapolating the present IPO interval's line beyond its ends; 0 by default.
    /// A timing the nominal model does not know, for the search's training models
    /// (`crate::search::training`), not for the held-out check, which has its own form.
    pub fn with_setpoint_lead(mut self, cycles: f64) -> Self {
        self.lead_position_cycles = cycles / self.velocity_cycles as f64;
        self
    }

    /// Integrates the mechanics with `n` sub-steps per velocity cycle (1 by default); used to show
    /// that the integration is converged.
    pub fn with_mech_substeps(mut self, n: usize) -> Self {
        self.mech_substeps = n.max(1);
        self
    }

    /// IPO period `Ts`, s.
    pub fn ipo_period(&self) -> f64 {
        self.ts
    }

    /// The state of the drive at rest at `position`, holding its load torque.
    pub fn at_rest(&self, position: f64) -> DriveState {
        let current = self.load / self.kt;
        DriveState {
            theta: position * self.c,
            omega: 0.0,
            integral: current / self.kiv,
            current,
            current_cmd_history: [current; MAX_DELAY_CYCLES + 2],
            velocity_cmd: 0.0,
            velocity_cmd_next: 0.0,
            setpoint: position,
            prev_position: position,
            prev_velocity: 0.0,
            prev_acceleration: 0.0,
            prev_current: current,
        }
    }

    /// Advances the drive by one IPO sample towards `setpoint` with `gains`, and returns the
    /// simulated quantities at the end of the sample.
    #[inline]
    pub fn step(&self, s: &mut DriveState, setpoint: f64, gains: Gains) -> DriveSample {
        let start = s.setpoint;
        let delta = setpoint - start;
        // Velocity feed-forward uses the slope of the current IPO interval.
        let feed_forward = gains.kf * delta / self.ts;
        let kv = kv_from_kp(gains.kp);
        let n = self.position_cycles as f64;
        for m in 0..self.position_cycles {
            // Fine interpolation: the setpoint at the instant the position loop samples.
            let reference = start + delta * ((m as f64 + self.lead_position_cycles) / n);
            let position = s.theta * self.inv_c;
            // One-cycle delay: the command computed now is applied from the next cycle on.
            s.velocity_cmd = s.velocity_cmd_next;
            s.velocity_cmd_next = kv * (reference - position) + feed_forward;
            let omega_ref = self.c * s.velocity_cmd;
            for _ in 0..self.velocity_cycles {
                self.velocity_cycle(s, omega_ref);
            }
        }
        s.setpoint = setpoint;

        let position = s.theta * self.inv_c;
        let velocity = (position - s.prev_position) / self.ts;
        let acceleration = (velocity - s.prev_velocity) / self.ts;
        let jerk = (acceleration - s.prev_acceleration) / self.ts;
        let sample = DriveSample {
            position,
            velocity,
            acceleration,
            jerk,
            current: s.current,
            current_change: s.current - s.prev_current,
        };
        s.prev_position = position;
        s.prev_velocity = velocity;
        s.prev_acceleration = acceleration;
        s.prev_current = s.current;
        sample
    }

    /// Velocity PI with clamp and anti-windup, current loop (delay + lag), mechanics: one `Tv`.
    #[inline(always)]
    fn velocity_cycle(&self, s: &mut DriveState, omega_ref: f64) {
        let error = omega_ref - s.omega;
        let integral = s.integral + error * self.tv;
        let unclamped = self.kpv * error + self.kiv * integral;
        let command = unclamped.clamp(-self.i_max, self.i_max);
        // Anti-windup by conditional integration: stop integrating while the clamp is active.
        if command == unclamped {
            s.integral = integral;
        }
        let h = &mut s.current_cmd_history;
        h.copy_within(0..MAX_DELAY_CYCLES + 1, 1);
        h[0] = command;
        // Transport delay of `delay_whole + delay_frac` cycles, linearly interpolated.
        let delayed = (1.0 - self.delay_frac) * h[self.delay_whole]
            + self.delay_frac * h[self.delay_whole + 1];
        s.current += self.lag_alpha * (delayed - s.current);

        // Mechanics J·ω̇ = kT·i − B·ω − Tc·tanh(ω/ωs) − T_load with the current held over the
        // cycle: Heun's method, the friction slope linearised at the start of the sub-step so
        // that one tanh serves both stages (second order like Heun; converged, see the
        // step-halving test).
        let drive_torque = self.kt * s.current - self.load;
        let dt = self.tv / self.mech_substeps as f64;
        for _ in 0..self.mech_substeps {
            let th = (s.omega * self.inv_omega_s).tanh();
            let friction = self.coulomb * th;
            // d/dω [Tc·tanh(ω/ωs)] = Tc/ωs·(1 − tanh²)
            let friction_slope = self.coulomb * self.inv_omega_s * (1.0 - th * th);
            let k1 = (drive_torque - self.viscous * s.omega - friction) * self.inv_inertia;
            let w2 = s.omega + dt * k1;
            let k2 =
                (drive_torque - self.viscous * w2 - friction - friction_slope * (w2 - s.omega))
                    * self.inv_inertia;
            let omega = s.omega + 0.5 * dt * (k1 + k2);
            s.theta += 0.5 * dt * (s.omega + omega);
            s.omega = omega;
        }
    }

    /// Simulates `setpoints` from `state` with the gains `gains(i)` for sample `i`, writing one
    /// sample per setpoint into `out` (which must have the same length).
    pub fn run(
        &self,
        state: &mut DriveState,
        setpoints: &[f64],
        mut gains: impl FnMut(usize) -> Gains,
        out: &mut [DriveSample],
    ) {
        debug_assert_eq!(setpoints.len(), out.len());
        for (i, (&q, o)) in setpoints.iter().zip(out.iter_mut()).enumerate() {
            *o = self.step(state, q, gains(i));
        }
    }
}

/// Complete state of one drive between two IPO samples (docs/model.md §3). `Copy`, so capture and resume
/// are exact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveState {
    /// Motor angle `θ`, rad.
    pub theta: f64,
    /// Motor speed `ω`, rad/s.
    pub omega: f64,
    /// Integral of the velocity error, rad.
    pub integral: f64,
    /// Motor current `i`, A.
    pub current: f64,
    /// Last current commands, newest first, A (for the transport delay).
    pub current_cmd_history: [f64; MAX_DELAY_CYCLES + 2],
    /// Velocity command applied in the present position cycle, unit/s.
    pub velocity_cmd: f64,
    /// Velocity command computed, applied from the next position cycle, unit/s.
    pub velocity_cmd_next: f64,
    /// Last IPO setpoint received, unit.
    pub setpoint: f64,
    /// Simulated position at the last IPO sample, unit (for backward differences).
    pub prev_position: f64,
    /// Backward-difference velocity at the last IPO sample, unit/s.
    pub prev_velocity: f64,
    /// Backward-difference acceleration at the last IPO sample, unit/s².
    pub prev_acceleration: f64,
    /// Motor current at the last IPO sample, A.
    pub prev_current: f64,
}

impl DriveState {
    /// Whether both states are the same bits, field by field: the states from which the same
    /// steps give the same bits (`==` takes `-0.0` for `0.0`).
    pub fn same_bits(&self, other: &DriveState) -> bool {
        // Destructured, so a new field cannot be left out.
        let scalars = |s: &DriveState| {
            let DriveState {
                theta,
                omega,
                integral,
                current,
                current_cmd_history: _,
                velocity_cmd,
                velocity_cmd_next,
                setpoint,
                prev_position,
                prev_velocity,
                prev_acceleration,
                prev_current,
            } = *s;
            [
                theta,
                omega,
                integral,
                current,
                velocity_cmd,
                velocity_cmd_next,
                setpoint,
                prev_position,
                prev_velocity,
                prev_acceleration,
                prev_current,
            ]
        };
        scalars(self)
            .iter()
            .chain(&self.current_cmd_history)
            .map(|x| x.to_bits())
            .eq(scalars(other)
                .iter()
                .chain(&other.current_cmd_history)
                .map(|x| x.to_bits()))
    }
}

/// Simulated quantities of one axis at one IPO sample. Velocity, acceleration and jerk are
/// backward differences of the simulated position at `Ts` (docs/model.md §7).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveSample {
    /// Axis position, unit.
    pub position: f64,
    /// Axis velocity, unit/s.
    pub velocity: f64,
    /// Axis acceleration, unit/s².
    pub acceleration: f64,
    /// Axis jerk, unit/s³.
    pub jerk: f64,
    /// Motor current, A.
    pub current: f64,
    /// Change of motor current over the IPO sample, A.
    pub current_change: f64,
}

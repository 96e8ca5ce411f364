//! A second simulator of the feed drive of docs/model.md §3, written in another form than
//! [`crate::drive`]: the current lag, the mechanics and the motor angle as one continuous
//! system in time — the current by its exact solution `i(t) = u + (i₀ − u)·e^(−t/τi)` inside
//! every stage, the mechanics `(θ, ω)` by classical Runge–Kutta (RK4) on that current — with the
//! transport delay as an exact delay of the zero-order-held current command (the command
//! switches inside a velocity cycle, at `frac(d)·Tv`) and the Coulomb friction evaluated exactly
//! at every stage.
//!
//! The nominal simulator instead discretises the lag exactly over a cycle with the current held,
//! blends the delayed commands linearly, and integrates the mechanics by Heun's method with the
//! friction slope linearised. Both discretise the same continuous model; how far their results
//! lie apart on a schedule is one held-out measure of how much the schedule leans on the detail
//! of one discretisation. The controllers (position loop every `Tp` with its one-cycle delay,
//! velocity PI every `Tv` with its clamp and conditional integration) are discrete by
//! definition and run at their own sample instants here too.
//!
//! [`Structure`] adds the structural differences a real axis has and the nominal model leaves
//! out: another current delay, Stribeck friction, a slower velocity loop, encoder quantisation
//! and lost motion at reversals.

use crate::axis::{Axis, Gains};
use crate::drive::DriveSample;
use crate::kv_from_kp;
use crate::profile::MachineProfile;

/// Friction laws of the motor side, N·m, as a function of the motor speed ω (rad/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Friction {
    /// `Tc·tanh(ω/ωs)` (docs/model.md §3).
    Coulomb,
    /// Stribeck: `(Tc + (Ts − Tc)·exp(−(ω/ωst)²))·tanh(ω/ωs)`, with `Ts = breakaway·Tc`.
    Stribeck {
        /// Breakaway torque over Coulomb torque, ≥ 1.
        breakaway: f64,
        /// Stribeck speed `ωst`, rad/s (motor).
        speed_rad_s: f64,
    },
}

/// What a held-out model changes in the structure of the drive (1 / `None` / 0: as nominal).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Structure {
    /// Current-loop transport delay, velocity cycles (`None`: the profile's).
    pub current_delay_cycles: Option<f64>,
    pub friction: Friction,
    /// The velocity PI runs every `velocity_period_factor · Tv` (1: every `Tv`), rounded so that
    /// whole PI cycles fill a position cycle.
    pub velocity_period_factor: usize,
    /// Motor encoder counts per motor revolution seen by the position loop, counted from the
    /// angle at rest and rounded (`None`: exact); the velocity loop sees the exact speed.
    pub encoder_counts_per_rev: Option<f64>,
    /// Lost motion between motor and axis at a reversal (backlash of a semi-closed loop): on a
    /// linear axis in mm, on a rotary axis in rad (0: none). The position loop sees the motor;
    /// the contour error sees the axis.
    pub lost_motion: PerKind,
    /// How far ahead of the position loop's sample instant the fine interpolation evaluates the
    /// setpoint path, in velocity cycles `Tv` (0: at the instant, docs/model.md §3; negative:
    /// behind, on the previous IPO interval where it reaches back). A timing offset between
    /// interpolator and drive that the profile does not know.
    pub setpoint_lead_cycles: f64,
    /// RK4 steps per piece of a velocity cycle (≥ 1).
    pub rk4_steps: usize,
}

/// One value for the linear axes and one for the rotary axes, in their units (mm, rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerKind {
    pub linear: f64,
    pub rotary: f64,
}

impl PerKind {
    /// The value of `axis`'s kind.
    pub fn of(self, axis: Axis) -> f64 {
        if axis.is_rotary() {
            self.rotary
        } else {
            self.linear
        }
    }
}

/// Where the axis stands, in its unit (mm, rad), that stood at `axis` before the motor moved to
/// `motor` (in the axis's unit too), with a lost motion of width `lost_motion` between them: it
/// stays while the motor moves inside the dead band and is dragged half the width behind beyond.
pub fn take_up(axis: f64, motor: f64, lost_motion: f64) -> f64 {
    let half = 0.5 * lost_motion;
    if motor - axis > half {
        motor - half
    } else if axis - motor > half {
        motor + half
    } else {
        axis
    }
}

impl Structure {
    /// The continuous model of docs/model.md §3 in this form, nothing added.
    pub const SAME_MODEL: Structure = Structure {
        current_delay_cycles: None,
        friction: Friction::Coulomb,
        velocity_period_factor: 1,
        encoder_counts_per_rev: None,
        lost_motion: PerKind {
            linear: 0.0,
            rotary: 0.0,
        },
        setpoint_lead_cycles: 0.0,
        rk4_steps: 1,
    };
}

/// Constants of one drive in the state-space form.
#[derive(Clone, Copy, Debug)]
pub struct StateSpaceDrive {
    /// Motor rad per axis unit.
    c: f64,
    inv_inertia: f64,
    viscous: f64,
    coulomb: f64,
    inv_omega_s: f64,
    load: f64,
    kt: f64,
    /// Velocity PI gains, A·s/rad and A/rad.
    kpv: f64,
    kiv: f64,
    i_max: f64,
    /// The setpoint lead, s.
    lead: f64,
    ts: f64,
    /// Velocity PI period, s.
    tv: f64,
    position_cycles: usize,
    /// Velocity PI cycles per position cycle.
    velocity_cycles: usize,
    structure: Structure,
    lost_motion: f64,
    /// The current command's transport delay inside a velocity cycle.
    delay: Delay,
}

/// The current command's transport delay `d = (whole + frac)·Tv`, as a velocity cycle sees it:
/// command `c_j` (issued `j` cycles ago) acts on `[t_j + d, t_j + d + Tv)`, so over each cycle
/// `c_whole+1` acts until `frac·Tv` and `c_whole` after it.
#[derive(Clone, Copy, Debug)]
struct Delay {
    whole: usize,
    /// The piece `[0, frac·Tv)` under the older command; none when the delay is whole cycles.
    older: Option<Piece>,
    /// The piece `[frac·Tv, Tv)` under the newer command.
    newer: Piece,
}

/// A piece of a velocity cycle with one current command held: its RK4 step `h`, s, and the
/// current lag's decay over half a step and a whole one, `e^(−h/2τi)` and `e^(−h/τi)`. A drive
/// has one or two ([`Delay`] fixes their lengths), so the exponentials are taken once.
#[derive(Clone, Copy, Debug)]
struct Piece {
    h: f64,
    half: f64,
    full: f64,
}

/// The whole state of a [`StateSpaceDrive`].
#[derive(Clone, Debug)]
pub struct StateSpaceState {
    theta: f64,
    omega: f64,
    current: f64,
    integral: f64,
    /// Current commands issued, oldest first; the last is the newest.
    commands: Vec<f64>,
    velocity_cmd: f64,
    velocity_cmd_next: f64,
    setpoint: f64,
    /// Slope of the previous IPO interval, unit/s (for a setpoint that lags into it).
    prev_slope: f64,
    /// Motor angle the encoder counts from, rad.
    encoder_origin: f64,
    /// Axis position behind the lost motion, axis unit.
    axis_position: f64,
    prev_position: f64,
    prev_velocity: f64,
    prev_acceleration: f64,
    prev_current: f64,
}

impl StateSpaceState {
    /// Motor current, A.
    pub fn current(&self) -> f64 {
        self.current
    }
}

impl StateSpaceDrive {
    /// The drive of `axis` of a validated profile with `structure`.
    pub fn new(profile: &MachineProfile, axis: Axis, structure: Structure) -> Self {
        let p = &profile.axes[axis];
        let kpv = p.velocity_kp_nms_per_rad / p.torque_constant_nm_per_a;
        // Whole PI cycles fill a position cycle: `factor · Tv`, rounded to fit.
        let per_position = profile.velocity_cycles_per_position();
        let velocity_cycles = (per_position / structure.velocity_period_factor.max(1)).max(1);
        let tv = profile.velocity_period_s * per_position as f64 / velocity_cycles as f64;
        let inv_tau_i = 1.0 / profile.current_lag_s;
        // The delay is a time: in cycles of the nominal `Tv`, whatever the PI's period.
        let delay = structure
            .current_delay_cycles
            .unwrap_or(profile.current_delay_cycles)
            * profile.velocity_period_s;
        let cycles = delay / tv;
        let frac = cycles - cycles.floor();
        let piece = |dt: f64| {
            let h = dt / structure.rk4_steps.max(1) as f64;
            Piece {
                h,
                half: (-0.5 * h * inv_tau_i).exp(),
                full: (-h * inv_tau_i).exp(),
            }
        };
        StateSpaceDrive {
            c: p.motor_rad_per_unit(),
            inv_inertia: 1.0 / p.inertia_kg_m2,
            viscous: p.viscous_nms_per_rad,
            coulomb: p.coulomb_nm,
            inv_omega_s: 1.0 / profile.coulomb_smoothing_rad_s,
            load: p.load_torque_nm,
            kt: p.torque_constant_nm_per_a,
            kpv,
            kiv: kpv / p.velocity_tn_s,
            i_max: p.max_current_a,
            lead: structure.setpoint_lead_cycles * profile.velocity_period_s,
            ts: profile.ipo_period_s,
            tv,
            position_cycles: profile.position_cycles_per_ipo(),
            velocity_cycles,
            structure,
            lost_motion: structure.lost_motion.of(axis),
            delay: Delay {
                whole: cycles.floor() as usize,
                older: (frac > 0.0).then(|| piece(frac * tv)),
                newer: piece((1.0 - frac) * tv),
            },
        }
    }

    /// At rest at `position`, holding the load.
    pub fn at_rest(&self, position: f64) -> StateSpaceState {
        let current = self.load / self.kt;
        // `⌈d/Tv⌉ + 2` commands: as far back as the delay reaches, and the newest.
        let held = self.delay.whole + usize::from(self.delay.older.is_some()) + 2;
        StateSpaceState {
            theta: position * self.c,
            omega: 0.0,
            current,
            integral: current / self.kiv,
            commands: vec![current; held],
            velocity_cmd: 0.0,
            velocity_cmd_next: 0.0,
            setpoint: position,
            prev_slope: 0.0,
            encoder_origin: position * self.c,
            axis_position: position,
            prev_position: position,
            prev_velocity: 0.0,
            prev_acceleration: 0.0,
            prev_current: current,
        }
    }

    /// One IPO sample towards `setpoint` with `gains`; the quantities at its end (the position
    /// is the axis's, behind any lost motion).
    pub fn step(&self, s: &mut StateSpaceState, setpoint: f64, gains: Gains) -> DriveSample {
        let start = s.setpoint;
        let slope = (setpoint - start) / self.ts;
        let kv = kv_from_kp(gains.kp);
        let tp = self.ts / self.position_cycles as f64;
        for m in 0..self.position_cycles {
            let t = m as f64 * tp + self.lead;
            // Before the interval's start the path is the previous interval's.
            let reference = start + if t < 0.0 { s.prev_slope } else { slope } * t;
            let measured = self.encoder(s, s.theta) / self.c;
            s.velocity_cmd = s.velocity_cmd_next;
            s.velocity_cmd_next = kv * (reference - measured) + gains.kf * slope;
            for _ in 0..self.velocity_cycles {
                self.velocity_cycle(s, self.c * s.velocity_cmd);
            }
        }
        s.setpoint = setpoint;
        s.prev_slope = slope;
        let position = s.axis_position;
        let velocity = (position - s.prev_position) / self.ts;
        let acceleration = (velocity - s.prev_velocity) / self.ts;
        let sample = DriveSample {
            position,
            velocity,
            acceleration,
            jerk: (acceleration - s.prev_acceleration) / self.ts,
            current: s.current,
            current_change: s.current - s.prev_current,
        };
        s.prev_position = position;
        s.prev_velocity = velocity;
        s.prev_acceleration = acceleration;
        s.prev_current = s.current;
        sample
    }

    /// The motor angle the position loop sees, rad: whole counts from the angle at rest.
    fn encoder(&self, s: &StateSpaceState, theta: f64) -> f64 {
        match self.structure.encoder_counts_per_rev {
            Some(counts) => {
                let q = std::f64::consts::TAU / counts;
                s.encoder_origin + ((theta - s.encoder_origin) / q).round() * q
            }
            None => theta,
        }
    }

    /// The velocity PI at the cycle's start, then the plant over the cycle, in pieces where the
    /// delayed command switches.
    fn velocity_cycle(&self, s: &mut StateSpaceState, omega_ref: f64) {
        let error = omega_ref - s.omega;
        let integral = s.integral + error * self.tv;
        let unclamped = self.kpv * error + self.kiv * integral;
        let command = unclamped.clamp(-self.i_max, self.i_max);
        if command == unclamped {
            s.integral = integral;
        }
        s.commands.rotate_left(1);
        *s.commands.last_mut().expect("held commands") = command;
        let Delay {
            whole,
            older,
            newer,
        } = self.delay;
        let n = s.commands.len();
        let (c_older, c_newer) = (s.commands[n - 2 - whole], s.commands[n - 1 - whole]);
        if let Some(piece) = older {
            self.integrate(s, c_older, piece);
        }
        self.integrate(s, c_newer, newer);
        self.follow_lost_motion(s);
    }

    /// The plant over `piece` with the current command `u` held: the current exactly, the
    /// mechanics by RK4 on it.
    fn integrate(&self, s: &mut StateSpaceState, u: f64, piece: Piece) {
        let Piece { h, half, full } = piece;
        for _ in 0..self.structure.rk4_steps.max(1) {
            let i0 = s.current;
            let i_half = u + (i0 - u) * half;
            let i_end = u + (i0 - u) * full;
            let w = s.omega;
            let k1 = self.acceleration(w, i0);
            let k2 = self.acceleration(w + 0.5 * h * k1, i_half);
            let k3 = self.acceleration(w + 0.5 * h * k2, i_half);
            let k4 = self.acceleration(w + h * k3, i_end);
            // θ̇ = ω at the four stages.
            s.theta +=
                h / 6.0 * (w + 2.0 * (w + 0.5 * h * k1) + 2.0 * (w + 0.5 * h * k2) + (w + h * k3));
            s.omega += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            s.current = i_end;
        }
    }

    /// `ω̇` from `J·ω̇ = kT·i − B·ω − F(ω) − T_load`.
    fn acceleration(&self, omega: f64, current: f64) -> f64 {
        (self.kt * current - self.viscous * omega - self.friction(omega) - self.load)
            * self.inv_inertia
    }

    fn friction(&self, omega: f64) -> f64 {
        let smooth = tanh(omega * self.inv_omega_s);
        match self.structure.friction {
            Friction::Coulomb => self.coulomb * smooth,
            Friction::Stribeck {
                breakaway,
                speed_rad_s,
            } => {
                let r = omega / speed_rad_s;
                self.coulomb * (1.0 + (breakaway - 1.0) * (-r * r).exp()) * smooth
            }
        }
    }

    /// The axis follows the motor once the lost motion is taken up (a dead band of its width).
    fn follow_lost_motion(&self, s: &mut StateSpaceState) {
        s.axis_position = take_up(s.axis_position, s.theta / self.c, self.lost_motion);
    }
}

/// `tanh x` as `1 − 2/(e^(2x) + 1)`: one `exp` where the library's `tanh` takes an `expm1`, which
/// is most of a replay's time (the friction is evaluated at every RK4 stage). Within 2e-16 of it
/// absolutely, which is all the friction `Tc·tanh(ω/ωs)` needs (near 0 the relative error grows,
/// the torque's absolute one does not); ±1 without overflow far out.
fn tanh(x: f64) -> f64 {
    1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
}

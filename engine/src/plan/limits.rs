//! Kinematic limits of the axes and the check of planned setpoints against them (docs/model.md §10,
//! step 5).

use crate::axis::{Axis, PerAxis};
use crate::kinematics::Joints;
use crate::profile::MachineProfile;
use serde::{Deserialize, Serialize};

/// A kinematic quantity the planner bounds, in the order of [`KinematicLimits`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kinematic {
    Velocity,
    Acceleration,
    Jerk,
}

impl Kinematic {
    pub const ALL: [Kinematic; 3] = [
        Kinematic::Velocity,
        Kinematic::Acceleration,
        Kinematic::Jerk,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kinematic::Velocity => "velocity",
            Kinematic::Acceleration => "acceleration",
            Kinematic::Jerk => "jerk",
        }
    }
}

/// A sample where an axis exceeds a kinematic limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LimitViolation {
    pub sample: usize,
    pub axis: Axis,
    pub quantity: Kinematic,
    /// Absolute value at the sample, unit/s, unit/s² or unit/s³.
    pub value: f64,
    pub limit: f64,
}

/// `[V, A, J]` of one axis, in unit/s, unit/s², unit/s³.
pub type KinematicLimits = [f64; 3];

/// The kinematic limits of every axis of a profile.
pub fn limits(profile: &MachineProfile) -> PerAxis<KinematicLimits> {
    profile.axes.map(|_, p| [p.v_max, p.a_max, p.j_max])
}

/// Every sample where a backward difference at `Ts` of the setpoints exceeds its limit.
pub fn check_limits(
    setpoints: &[Joints],
    ts: f64,
    lim: &PerAxis<KinematicLimits>,
) -> Vec<LimitViolation> {
    let mut out = Vec::new();
    for axis in Axis::ALL {
        let i = axis.index();
        let (mut v_prev, mut a_prev) = (0.0, 0.0);
        for k in 1..setpoints.len() {
            let v = (setpoints[k][i] - setpoints[k - 1][i]) / ts;
            let a = (v - v_prev) / ts;
            let j = (a - a_prev) / ts;
            for (quantity, value) in Kinematic::ALL.into_iter().zip([v, a, j]) {
                let limit = lim[axis][quantity as usize];
                if value.abs() > limit * (1.0 + 1e-9) {
                    out.push(LimitViolation {
                        sample: k,
                        axis,
                        quantity,
                        value: value.abs(),
                        limit,
                    });
                }
            }
            v_prev = v;
            a_prev = a;
        }
    }
    out
}

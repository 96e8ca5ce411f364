//! The models a `robust` search scores every candidate on (`preset: robust`, docs/model.md §16).
//!
//! A schedule fitted to one model's fine timing does not hold on an axis whose setpoint
//! arrives a little earlier or later: on `wave --passes 1` one `Tv` (125 µs) of timing costs a
//! sixth of the improvement on a held-out model. The robust search therefore minimises the
//! mean of the horizon cost (Eq. 15) over the nominal model and these *training* models, each a
//! parametric change of the nominal simulator ([`DriveParams`]), so every model's drive state
//! has the nominal one's form and each step starts all of them from the nominal state.
//!
//! They are not the held-out models (`crate::heldout`): those are another simulator
//! (continuous form, exact delay) at twice the timing offset and other structural changes, and
//! no search scores on them.

use crate::axis::PerAxis;
use crate::drive::DriveParams;
use crate::profile::MachineProfile;

/// One training model: the nominal drive with its setpoint sampled `lead_cycles` velocity-loop
/// cycles early (late when negative).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainingModel {
    pub name: &'static str,
    /// Setpoint lead, in velocity-loop cycles `Tv`.
    pub lead_cycles: f64,
}

/// The training models beside the nominal one, in order.
pub const TRAINING_MODELS: [TrainingModel; 2] = [
    TrainingModel {
        name: "setpoint timing half a Tv early",
        lead_cycles: 0.5,
    },
    TrainingModel {
        name: "setpoint timing half a Tv late",
        lead_cycles: -0.5,
    },
];

/// The drives of every training model of `profile`, per axis.
pub fn training_drives(profile: &MachineProfile) -> Vec<PerAxis<DriveParams>> {
    TRAINING_MODELS
        .iter()
        .map(|m| {
            PerAxis::from_fn(|a| DriveParams::new(profile, a).with_setpoint_lead(m.lead_cycles))
        })
        .collect()
}

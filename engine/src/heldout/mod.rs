//! The held-out check: what a schedule keeps on models that differ from the nominal one in
//! *structure*, not only in parameters (docs/model.md §15).
//!
//! [`crate::robustness`] moves inertia, friction and the current lag; REF and OGA move together
//! there. A real axis also differs in form: another discretisation of the same loops, another
//! current delay, Stribeck friction, a slower velocity loop, a quantised encoder, lost motion at
//! reversals. [`variants`] are such models. They are *held out*: no search, calibration or
//! pre-pass scores a candidate on them (nothing outside this module and the report builder
//! names them), so the improvement on them is what a schedule fitted to the nominal model's
//! detail would give a machine that lacks that detail.
//!
//! One of them is a second, independent simulator of the nominal model ([`drive`]: a
//! continuous form: the current exact, the mechanics by RK4, an exact transport delay); ARCHITECTURE.md records
//! how far the two simulators agree.

pub mod drive;

use crate::axis::{Axis, Gains, PerAxis};
use crate::contour::improvement_pct;
use crate::drive::DriveParams;
use crate::robustness::ScheduleOnModels;
use crate::trajectory::{Machine, Run};
use drive::{Friction, PerKind, StateSpaceDrive, Structure};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How a held-out model simulates a drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Form {
    /// The nominal simulator with `mech_substeps` Heun steps per velocity cycle.
    Nominal { mech_substeps: usize },
    /// The state-space simulator of [`drive`].
    StateSpace(Structure),
}

/// One held-out model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variant {
    pub name: &'static str,
    pub form: Form,
}

impl Variant {
    /// The lost motion between motor and axis on this model (none on the nominal simulator).
    pub fn lost_motion(&self) -> PerKind {
        match self.form {
            Form::Nominal { .. } => Structure::SAME_MODEL.lost_motion,
            Form::StateSpace(structure) => structure.lost_motion,
        }
    }
}

/// The held-out models, in report order. The first is the independent simulator of the
/// nominal model itself; each later state-space one changes one thing of it.
pub fn variants() -> Vec<Variant> {
    let same = Structure::SAME_MODEL;
    vec![
        Variant {
            name: "independent simulator (continuous form, RK4, exact delay)",
            form: Form::StateSpace(same),
        },
        Variant {
            name: "mechanics with 4 sub-steps (nominal simulator)",
            form: Form::Nominal { mech_substeps: 4 },
        },
        Variant {
            name: "setpoint timing one Tv early",
            form: Form::StateSpace(Structure {
                setpoint_lead_cycles: 1.0,
                ..same
            }),
        },
        Variant {
            name: "setpoint timing one Tv late",
            form: Form::StateSpace(Structure {
                setpoint_lead_cycles: -1.0,
                ..same
            }),
        },
        Variant {
            name: "current delay 2.5 Tv",
            form: Form::StateSpace(Structure {
                current_delay_cycles: Some(2.5),
                ..same
            }),
        },
        Variant {
            name: "velocity loop at half the rate (about 2 Tv)",
            form: Form::StateSpace(Structure {
                velocity_period_factor: 2,
                ..same
            }),
        },
        Variant {
            name: "Stribeck friction (breakaway 1.5·Tc below 10 rad/s)",
            form: Form::StateSpace(Structure {
                friction: Friction::Stribeck {
                    breakaway: 1.5,
                    speed_rad_s: 10.0,
                },
                ..same
            }),
        },
        Variant {
            name: "encoder of 2^16 counts per motor revolution",
            form: Form::StateSpace(Structure {
                encoder_counts_per_rev: Some(65_536.0),
                ..same
            }),
        },
        Variant {
            name: "uncompensated lost motion 2 µm (20 µrad on A, C) at reversals",
            form: Form::StateSpace(Structure {
                lost_motion: PerKind {
                    linear: 0.002,
                    rotary: 20e-6,
                },
                ..same
            }),
        },
    ]
}

/// `gains(k)` for the interval ending at sample `k` replayed on the whole trajectory with
/// `form`.
pub fn replay(machine: &Machine, form: Form, gains: impl Fn(usize) -> PerAxis<Gains>) -> Run {
    match form {
        Form::Nominal { mech_substeps } => {
            let mut m = machine.clone();
            m.drives = PerAxis::from_fn(|a| {
                DriveParams::new(&m.profile, a).with_mech_substeps(mech_substeps)
            });
            m.simulate(gains)
        }
        Form::StateSpace(structure) => {
            let setpoints = &machine.trajectory.setpoints;
            let samples = PerAxis::from_fn(|a: Axis| {
                let drive = StateSpaceDrive::new(&machine.profile, a, structure);
                let mut state = drive.at_rest(setpoints[0][a.index()]);
                let mut out = Vec::with_capacity(setpoints.len());
                out.push(crate::drive::DriveSample {
                    position: setpoints[0][a.index()],
                    current: state.current(),
                    ..Default::default()
                });
                for (k, q) in setpoints.iter().enumerate().skip(1) {
                    out.push(drive.step(&mut state, q[a.index()], gains(k)[a]));
                }
                out
            });
            machine.run_of(samples)
        }
    }
}

/// REF and OGA on one held-out model: mean |ε_C| over the cutting samples, µm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeldOutCase {
    pub variant: String,
    pub ref_mean_abs_um: f64,
    pub oga_mean_abs_um: f64,
    pub improvement_pct: f64,
    /// The model's floor ([`floor_um`]), µm; `None` in a report stored before floors were
    /// computed.
    #[serde(default)]
    pub floor_um: Option<f64>,
}

impl HeldOutCase {
    /// What perfect tracking would show on this model, %: its floor's improvement over REF,
    /// when the floor is known, takes at least 1 % of REF off (below that it is not worth a
    /// line) and leaves something to gain (a floor at or above REF leaves nothing).
    pub fn ceiling_pct(&self) -> Option<f64> {
        let ceiling = improvement_pct(self.ref_mean_abs_um, self.floor_um?);
        (ceiling > 0.0 && ceiling < CEILING_WORTH_A_LINE_PCT).then_some(ceiling)
    }
}

impl HeldOut {
    /// The case of the model that hurts most.
    pub fn worst_case(&self) -> Option<&HeldOutCase> {
        self.cases.iter().find(|c| c.variant == self.worst_variant)
    }

    /// The worst model's floor (µm) and ceiling (%), when [`HeldOutCase::ceiling_pct`] names one.
    pub fn worst_ceiling(&self) -> Option<(f64, f64)> {
        let worst = self.worst_case()?;
        Some((worst.floor_um?, worst.ceiling_pct()?))
    }
}

/// [`HeldOutCase::ceiling_pct`] names a ceiling below this, %.
pub const CEILING_WORTH_A_LINE_PCT: f64 = 99.0;

/// The schedule's improvement over the reference gains on every held-out model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeldOut {
    /// Improvement on the nominal model, %.
    pub nominal_pct: f64,
    /// Lowest improvement over the held-out models, %, and the model that gives it (the one
    /// that hurts most).
    pub worst_pct: f64,
    pub worst_variant: String,
    /// Median improvement over the held-out models, %.
    pub median_pct: f64,
    /// `worst_pct / nominal_pct` (0 when the nominal improvement is not positive).
    pub worst_share: f64,
    /// The lowest share of what a model allows that the schedule shows there ([`PossibleShare`]);
    /// `None` in a report stored before floors, without a positive nominal improvement, or
    /// when no model allows anything.
    #[serde(default)]
    pub worst_share_of_possible: Option<PossibleShare>,
    pub cases: Vec<HeldOutCase>,
}

/// What the schedule shows on a model against what the model allows: the nominal improvement,
/// capped by the model's ceiling `improvement_pct(REF, floor)` where that is lower. So the
/// error that no gain removes (a lost motion's floor) does not count against the schedule, and
/// everything else does as in `worst_share`. Models that allow nothing (floor ≥ REF) are left
/// out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PossibleShare {
    /// `improvement_pct / min(nominal_pct, ceiling)` on `variant`.
    pub share: f64,
    pub variant: String,
}

/// REF (`reference`, held) and the schedule replayed on the held-out model `variant`, whose
/// floor is `floor_um` (its entry of [`floors_um`], walked once for every model).
pub fn case(
    machine: &Machine,
    variant: &Variant,
    reference: PerAxis<Gains>,
    schedule: &[PerAxis<Gains>],
    floor_um: f64,
) -> HeldOutCase {
    let (r, o) = rayon::join(
        || mean_on(machine, variant, |_| reference),
        || mean_on(machine, variant, |k| schedule[k]),
    );
    case_of(variant, r, o, floor_um)
}

/// The mean |ε_C| over the cutting samples when every motor follows its setpoint exactly
/// behind `lost_motion`, µm: the error of what lies between motor and tool, which no
/// position-loop gain removes, since the loop sees the motor. Without lost motion the axes are
/// the setpoints, and the floor is the setpoints' own contour error (computed, not assumed 0;
/// 0.0 exactly where the reference passes through every setpoint's contact point).
/// `improvement_pct(REF, floor)` is what perfect tracking would show on a model with this
/// floor; it is not a strict bound (a lag can cancel part of a dead band's offset).
pub fn floor_um(machine: &Machine, lost_motion: PerKind) -> f64 {
    let setpoints = &machine.trajectory.setpoints;
    let samples = PerAxis::from_fn(|a: Axis| {
        let mut axis = setpoints[0][a.index()];
        setpoints
            .iter()
            .map(|q| {
                axis = drive::take_up(axis, q[a.index()], lost_motion.of(a));
                crate::drive::DriveSample {
                    position: axis,
                    ..Default::default()
                }
            })
            .collect()
    });
    machine
        .run_of(samples)
        .contour_summary(&machine.trajectory.cutting)
        .mean_abs_um
}

/// [`floor_um`] of every held-out model, in the order of [`variants`]; models with the same lost
/// motion share one contact walk.
pub fn floors_um(machine: &Machine) -> Vec<f64> {
    let mut walked: Vec<(PerKind, f64)> = Vec::new();
    variants()
        .iter()
        .map(|v| {
            let lost_motion = v.lost_motion();
            if let Some(&(_, floor)) = walked.iter().find(|(w, _)| *w == lost_motion) {
                return floor;
            }
            let floor = floor_um(machine, lost_motion);
            walked.push((lost_motion, floor));
            floor
        })
        .collect()
}

/// REF (`reference`, held) on every held-out model, in the order of [`variants`]: the mean
/// |ε_C| over the cutting samples, µm. It depends only on the prepared job, not on the search,
/// so a server computes it in the job's reference task, beside the segments.
pub fn reference_means(machine: &Machine, reference: PerAxis<Gains>) -> Vec<f64> {
    variants()
        .par_iter()
        .map(|v| mean_on(machine, v, |_| reference))
        .collect()
}

/// The schedule replayed on every held-out model, side by side on the cores, against REF on
/// the same models (`reference`, from [`reference_means`]) and `nominal_pct`, the improvement on
/// the nominal model. `None` when `reference` does not have one mean per model.
pub fn held_out(
    machine: &Machine,
    reference: &[f64],
    schedule: &[PerAxis<Gains>],
    nominal_pct: f64,
) -> Option<HeldOut> {
    let part = held_out_part(machine, reference, schedule, variants().len())?;
    Some(summarize(part.cases, nominal_pct))
}

/// The held-out models a server's `robustness` task replays the schedule on: those from this
/// one on (Stribeck friction, the encoder, the lost motion and the slower velocity loop, about
/// 3.5 nominal replays' worth of the nine's eight), beside the verify task, which replays the
/// first ones. A held-out replay costs about four nominal ones, so the verify's nine outweighed
/// the robustness task's twelve perturbed ones (docs/design/tasks-and-leases.md).
pub const TASK_HELD_OUT_FROM: usize = 5;

/// The held-out replays of a verify task: its cases (the first `cases.len()` models) and every
/// model's floor, which [`join`] completes with the rest of the models' replays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeldOutPart {
    pub cases: Vec<HeldOutCase>,
    /// [`floors_um`]: every model's, µm.
    pub floors_um: Vec<f64>,
}

/// The schedule replayed on the first `models` held-out models against REF there
/// (`reference`: every model's, from [`reference_means`]), with every model's floor. `None`
/// when `reference` does not have one mean per model or `models` exceeds them.
pub fn held_out_part(
    machine: &Machine,
    reference: &[f64],
    schedule: &[PerAxis<Gains>],
    models: usize,
) -> Option<HeldOutPart> {
    let all = variants();
    if reference.len() != all.len() || models > all.len() {
        return None;
    }
    let (oga, floors_um) = rayon::join(
        || schedule_on_held_out(machine, schedule, 0..models),
        || floors_um(machine),
    );
    let cases = (all
        .iter()
        .zip(reference)
        .zip(oga.mean_abs_um)
        .zip(&floors_um))
    .map(|(((v, &r), o), &floor)| case_of(v, r, o, floor))
    .collect();
    Some(HeldOutPart { cases, floors_um })
}

/// The schedule replayed on the held-out models `models` of [`variants`]: the mean |ε_C| over
/// the cutting samples of each, µm, side by side on the cores.
pub fn schedule_on_held_out(
    machine: &Machine,
    schedule: &[PerAxis<Gains>],
    models: std::ops::Range<usize>,
) -> ScheduleOnModels {
    ScheduleOnModels {
        from: models.start,
        mean_abs_um: variants()[models]
            .par_iter()
            .map(|v| mean_on(machine, v, |k| schedule[k]))
            .collect(),
    }
}

/// The held-out summary of a verify task's `part` and the rest of the models' replays (`rest`,
/// from [`schedule_on_held_out`]), against REF on every model (`reference`) and `nominal_pct`:
/// bit for bit what [`held_out`] gives in one process. `None` when the parts do not cover every
/// model once, in order, or `reference` and the floors do not have one entry per model.
pub fn join(
    part: HeldOutPart,
    rest: &ScheduleOnModels,
    reference: &[f64],
    nominal_pct: f64,
) -> Option<HeldOut> {
    let all = variants();
    let n = all.len();
    let covered = part.cases.len() == rest.from && rest.from + rest.mean_abs_um.len() == n;
    if !covered || reference.len() != n || part.floors_um.len() != n {
        return None;
    }
    let mut cases = part.cases;
    cases.extend((rest.from..n).map(|i| {
        case_of(
            &all[i],
            reference[i],
            rest.mean_abs_um[i - rest.from],
            part.floors_um[i],
        )
    }));
    Some(summarize(cases, nominal_pct))
}

/// The mean |ε_C| over the cutting samples of `gains` replayed on `variant`, µm.
fn mean_on(machine: &Machine, variant: &Variant, gains: impl Fn(usize) -> PerAxis<Gains>) -> f64 {
    replay(machine, variant.form, gains)
        .contour_summary(&machine.trajectory.cutting)
        .mean_abs_um
}

fn case_of(
    variant: &Variant,
    ref_mean_abs_um: f64,
    oga_mean_abs_um: f64,
    floor: f64,
) -> HeldOutCase {
    HeldOutCase {
        variant: variant.name.to_string(),
        ref_mean_abs_um,
        oga_mean_abs_um,
        improvement_pct: improvement_pct(ref_mean_abs_um, oga_mean_abs_um),
        floor_um: Some(floor),
    }
}

/// The summary of `cases` (not empty) against `nominal_pct`.
pub fn summarize(cases: Vec<HeldOutCase>, nominal_pct: f64) -> HeldOut {
    let worst = cases
        .iter()
        .min_by(|a, b| a.improvement_pct.total_cmp(&b.improvement_pct))
        .expect("held-out models exist");
    let median_pct = crate::robustness::median(cases.iter().map(|c| c.improvement_pct).collect());
    HeldOut {
        nominal_pct,
        worst_pct: worst.improvement_pct,
        worst_variant: worst.variant.clone(),
        median_pct,
        worst_share: if nominal_pct > 0.0 {
            worst.improvement_pct / nominal_pct
        } else {
            0.0
        },
        worst_share_of_possible: worst_share_of_possible(&cases, nominal_pct),
        cases,
    }
}

/// The [`PossibleShare`] of the model where it is lowest (the first on a tie).
fn worst_share_of_possible(cases: &[HeldOutCase], nominal_pct: f64) -> Option<PossibleShare> {
    if nominal_pct <= 0.0 {
        return None;
    }
    let mut worst: Option<PossibleShare> = None;
    for c in cases {
        let allowed = nominal_pct.min(improvement_pct(c.ref_mean_abs_um, c.floor_um?));
        if allowed <= 0.0 {
            continue;
        }
        let share = c.improvement_pct / allowed;
        if worst.as_ref().is_none_or(|w| share < w.share) {
            worst = Some(PossibleShare {
                share,
                variant: c.variant.clone(),
            });
        }
    }
    worst
}

//! How a schedule computed on the nominal model fares on perturbed ones.
//!
//! A real machine differs from its profile by far more than two implementations of the model (docs/model.md) do.
//! [`assess`] replays the reference gains and the schedule on profiles whose inertia (±10 %),
//! Coulomb and viscous friction (±20 %) and current-loop lag `τi` (±20 %) are changed on every
//! axis, one at a time, and in a few seeded random combinations within the same bounds, and
//! reports the improvement of the schedule over the reference gains on each. The schedule and the
//! reference gains are not re-optimised: this is the schedule the machine would run.

use crate::axis::Gains;
use crate::axis::PerAxis;
use crate::drive::DriveParams;
use crate::profile::MachineProfile;
use crate::trajectory::Machine;
use serde::{Deserialize, Serialize};

/// Relative bound of the inertia perturbation.
pub const INERTIA: f64 = 0.10;
/// Relative bound of the friction (Coulomb and viscous) perturbations.
pub const FRICTION: f64 = 0.20;
/// Relative bound of the current-loop lag perturbation.
pub const CURRENT_LAG: f64 = 0.20;
/// Seeded random combinations assessed besides the one-at-a-time cases.
pub const RANDOM_CASES: u64 = 4;

/// The factors one perturbed model applies to the nominal profile (1 = unchanged).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Factors {
    pub inertia: f64,
    pub coulomb: f64,
    pub viscous: f64,
    pub current_lag: f64,
}

impl Factors {
    pub const NOMINAL: Factors = Factors {
        inertia: 1.0,
        coulomb: 1.0,
        viscous: 1.0,
        current_lag: 1.0,
    };

    /// `profile` with these factors on every axis.
    pub fn apply(&self, profile: &MachineProfile) -> MachineProfile {
        let mut p = profile.clone();
        p.name = format!("{} ({})", profile.name, self.label());
        p.current_lag_s *= self.current_lag;
        for axis in crate::axis::Axis::ALL {
            let a = &mut p.axes[axis];
            a.inertia_kg_m2 *= self.inertia;
            a.coulomb_nm *= self.coulomb;
            a.viscous_nms_per_rad *= self.viscous;
        }
        p
    }

    /// `J ×1.10`, `Tc ×0.80, τi ×1.20`, …: the factors that differ from 1.
    pub fn label(&self) -> String {
        let parts: Vec<String> = [
            ("J", self.inertia),
            ("Tc", self.coulomb),
            ("B", self.viscous),
            ("τi", self.current_lag),
        ]
        .iter()
        .filter(|(_, f)| (*f - 1.0).abs() > 1e-12)
        .map(|(n, f)| format!("{n} ×{f:.3}"))
        .collect();
        if parts.is_empty() {
            "nominal".into()
        } else {
            parts.join(", ")
        }
    }
}

/// The perturbed models assessed: each parameter at both ends of its bound, then
/// [`RANDOM_CASES`] combinations drawn uniformly within the bounds (SplitMix64, fixed seeds).
pub fn cases() -> Vec<Factors> {
    let n = Factors::NOMINAL;
    let mut cases = Vec::new();
    for sign in [-1.0, 1.0] {
        cases.push(Factors {
            inertia: 1.0 + sign * INERTIA,
            ..n
        });
        cases.push(Factors {
            coulomb: 1.0 + sign * FRICTION,
            ..n
        });
        cases.push(Factors {
            viscous: 1.0 + sign * FRICTION,
            ..n
        });
        cases.push(Factors {
            current_lag: 1.0 + sign * CURRENT_LAG,
            ..n
        });
    }
    for seed in 1..=RANDOM_CASES {
        let mut state = seed;
        let mut within = |bound: f64| 1.0 + bound * (2.0 * uniform(&mut state) - 1.0);
        cases.push(Factors {
            inertia: within(INERTIA),
            coulomb: within(FRICTION),
            viscous: within(FRICTION),
            current_lag: within(CURRENT_LAG),
        });
    }
    cases
}

/// The median of `values` (the mean of the middle two for an even count); `values` not empty.
pub(crate) fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    if values.len().is_multiple_of(2) {
        0.5 * (values[mid - 1] + values[mid])
    } else {
        values[mid]
    }
}

/// SplitMix64 → [0, 1): seeded, reproducible draws (also the sensor noise of the identify tests).
pub(crate) fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// One perturbed model: REF and OGA mean `|ε_C|` over the cutting samples, µm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    pub factors: Factors,
    pub label: String,
    pub ref_mean_abs_um: f64,
    pub oga_mean_abs_um: f64,
    pub improvement_pct: f64,
}

/// The schedule's improvement across the perturbed models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robustness {
    /// Improvement on the nominal model, %.
    pub nominal_pct: f64,
    /// Lowest improvement over the cases, %, and its case.
    pub worst_pct: f64,
    pub worst_case: String,
    /// Median improvement over the cases, %.
    pub median_pct: f64,
    /// `worst_pct / nominal_pct`: the share of the nominal improvement kept in the worst case.
    pub worst_share: f64,
    /// The one-at-a-time parameter whose worse end costs the most improvement.
    pub most_harmful: String,
    pub cases: Vec<Case>,
}

/// REF on every model the schedule is checked on, each in its family's order: the mean |ε_C|
/// over the cutting samples with the reference gains held, µm. It depends only on the prepared
/// job, not on the search, so a server computes it as a task of its own beside the pre-passes
/// and segments.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceOnModels {
    /// On every case of [`cases`].
    pub mean_abs_um: Vec<f64>,
    /// On every held-out model of [`crate::heldout::variants`] (empty in a result stored before
    /// the reference task replayed them: the verify task then does).
    #[serde(default)]
    pub held_out_um: Vec<f64>,
}

/// `machine` with the drive parameters of a perturbed model.
fn perturbed(machine: &Machine, factors: &Factors) -> Machine {
    let mut m = machine.clone();
    m.profile = factors.apply(&machine.profile);
    m.drives = PerAxis::from_fn(|a| DriveParams::new(&m.profile, a));
    m
}

/// Replays `reference` (constant) on every case of [`cases`] and every held-out model.
pub fn reference_on_models(machine: &Machine, reference: PerAxis<Gains>) -> ReferenceOnModels {
    let cutting = &machine.trajectory.cutting;
    ReferenceOnModels {
        mean_abs_um: cases()
            .iter()
            .map(|f| {
                perturbed(machine, f)
                    .simulate_constant(reference)
                    .contour_summary(cutting)
                    .mean_abs_um
            })
            .collect(),
        held_out_um: crate::heldout::reference_means(machine, reference),
    }
}

/// The schedule replayed on models `from..from + mean_abs_um.len()` of a list: the perturbed
/// [`cases`] (a server replays the first [`TASK_MODELS`] in a `robustness` task beside the
/// verify task, which replays the rest) or the held-out `crate::heldout::variants` (the
/// robustness task replays those from `crate::heldout::TASK_HELD_OUT_FROM` on): the mean |ε_C|
/// over the cutting samples of each, µm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleOnModels {
    pub from: usize,
    pub mean_abs_um: Vec<f64>,
}

/// The cases of [`cases`] a server's `robustness` task replays the schedule on; its verify task
/// replays the others, and the schedule on every held-out model. Now all of them: on the whole
/// impeller a held-out replay takes about four nominal ones (its friction at every RK4 stage),
/// so the verify's nine (≈100 s) outweigh the twelve here (≈30 s) and the split point is at the
/// end (docs/design/tasks-and-leases.md).
pub const TASK_MODELS: usize = 8 + RANDOM_CASES as usize;

/// Replays `schedule` (per sample) on the cases `models` of [`cases`].
pub fn schedule_on_models(
    machine: &Machine,
    schedule: &[PerAxis<Gains>],
    models: std::ops::Range<usize>,
) -> ScheduleOnModels {
    let cutting = &machine.trajectory.cutting;
    let factors = cases();
    ScheduleOnModels {
        from: models.start,
        mean_abs_um: factors[models]
            .iter()
            .map(|f| {
                perturbed(machine, f)
                    .simulate(|k| schedule[k])
                    .contour_summary(cutting)
                    .mean_abs_um
            })
            .collect(),
    }
}

/// Replays `schedule` (per sample) on every case of [`cases`], against REF on the same case
/// (`reference`, from [`reference_on_models`]). `None` when `reference` does not have one mean
/// per case.
pub fn assess(
    machine: &Machine,
    reference: &ReferenceOnModels,
    schedule: &[PerAxis<Gains>],
    nominal_pct: f64,
) -> Option<Robustness> {
    if reference.mean_abs_um.len() != cases().len() {
        return None;
    }
    let oga = schedule_on_models(machine, schedule, 0..cases().len());
    summarize(reference, &[oga], nominal_pct)
}

/// The robustness of a schedule from REF and the schedule on every case of [`cases`]
/// (`schedule`: replays that together cover each case once, in any split) and the improvement on
/// the nominal model, %. `None` unless both cover every case.
pub fn summarize(
    reference: &ReferenceOnModels,
    schedule: &[ScheduleOnModels],
    nominal_pct: f64,
) -> Option<Robustness> {
    let factors = cases();
    if reference.mean_abs_um.len() != factors.len() {
        return None;
    }
    let mut oga = vec![None; factors.len()];
    for part in schedule {
        for (i, &m) in part.mean_abs_um.iter().enumerate() {
            let slot = oga.get_mut(part.from + i)?;
            if slot.replace(m).is_some() {
                return None;
            }
        }
    }
    let oga: Vec<f64> = oga.into_iter().collect::<Option<_>>()?;
    let cases: Vec<Case> = factors
        .into_iter()
        .zip(&reference.mean_abs_um)
        .zip(oga)
        .map(|((factors, &r), o)| Case {
            label: factors.label(),
            factors,
            ref_mean_abs_um: r,
            oga_mean_abs_um: o,
            improvement_pct: crate::contour::improvement_pct(r, o),
        })
        .collect();
    let worst = cases
        .iter()
        .min_by(|a, b| a.improvement_pct.total_cmp(&b.improvement_pct))
        .expect("cases are not empty");
    let median = median(cases.iter().map(|c| c.improvement_pct).collect());
    // The one-at-a-time cases are the first eight: parameter i at −bound (i) and +bound (4 + i).
    let names = [
        "inertia",
        "coulomb friction",
        "viscous friction",
        "current-loop lag",
    ];
    let most_harmful = (0..4)
        .min_by(|&i, &j| {
            let worse = |p: usize| cases[p].improvement_pct.min(cases[p + 4].improvement_pct);
            worse(i).total_cmp(&worse(j))
        })
        .map(|i| names[i].to_string())
        .expect("four parameters");
    Some(Robustness {
        nominal_pct,
        worst_pct: worst.improvement_pct,
        worst_case: worst.label.clone(),
        median_pct: median,
        worst_share: if nominal_pct > 0.0 {
            worst.improvement_pct / nominal_pct
        } else {
            0.0
        },
        most_harmful,
        cases,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_one_at_a_time_cases_come_first_and_random_ones_stay_within_their_bounds() {
        let c = cases();
        assert_eq!(c.len(), 8 + RANDOM_CASES as usize);
        assert_eq!(c[0].inertia, 0.9);
        assert_eq!(c[4].inertia, 1.1);
        assert_eq!(c[7].current_lag, 1.2);
        for f in &c[8..] {
            assert!((f.inertia - 1.0).abs() <= INERTIA && f.inertia != 1.0);
            assert!((f.coulomb - 1.0).abs() <= FRICTION);
            assert!((f.viscous - 1.0).abs() <= FRICTION);
            assert!((f.current_lag - 1.0).abs() <= CURRENT_LAG);
        }
        assert_eq!(c, cases(), "seeded: the same cases every time");
    }

    fn means(from: usize, to: usize) -> ScheduleOnModels {
        ScheduleOnModels {
            from,
            mean_abs_um: (from..to).map(|i| 0.1 + 0.01 * i as f64).collect(),
        }
    }

    #[test]
    fn the_schedule_replayed_in_parts_summarises_as_in_one_and_each_case_must_come_once() {
        let n = cases().len();
        let reference = ReferenceOnModels {
            mean_abs_um: (0..n).map(|i| 1.0 + 0.1 * i as f64).collect(),
            held_out_um: Vec::new(),
        };
        let whole = summarize(&reference, &[means(0, n)], 90.0).expect("every case");
        let split = [means(5, n), means(0, 5)];
        assert_eq!(summarize(&reference, &split, 90.0), Some(whole.clone()));
        assert_eq!(whole.cases.len(), n);
        assert_eq!(whole.cases[3].oga_mean_abs_um, 0.13);
        assert_eq!(
            summarize(&reference, &[means(0, n - 1)], 90.0),
            None,
            "one missing"
        );
        let twice = [means(0, n), means(n - 1, n)];
        assert_eq!(summarize(&reference, &twice, 90.0), None, "one twice");
        assert_eq!(
            summarize(&reference, &[means(1, n + 1)], 90.0),
            None,
            "past the last"
        );
        let short = ReferenceOnModels {
            mean_abs_um: vec![1.0; n - 1],
            held_out_um: Vec::new(),
        };
        assert_eq!(summarize(&short, &[means(0, n)], 90.0), None);
    }

    #[test]
    fn factors_scale_every_axis_and_the_lag() {
        let p = MachineProfile::mikron_ucp710();
        let f = Factors {
            inertia: 1.1,
            coulomb: 0.8,
            viscous: 1.2,
            current_lag: 0.8,
        };
        let q = f.apply(&p);
        for axis in crate::axis::Axis::ALL {
            assert_eq!(q.axes[axis].inertia_kg_m2, p.axes[axis].inertia_kg_m2 * 1.1);
            assert_eq!(q.axes[axis].coulomb_nm, p.axes[axis].coulomb_nm * 0.8);
        }
        assert_eq!(q.current_lag_s, p.current_lag_s * 0.8);
        assert_eq!(Factors::NOMINAL.apply(&p).axes, p.axes);
        assert_eq!(f.label(), "J ×1.100, Tc ×0.800, B ×1.200, τi ×0.800");
    }
}

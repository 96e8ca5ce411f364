//! The search problem: tuned axes, candidate gain changes and the constraint limits (Eqs. 17–21).

use super::options::{Case, Member, SearchOptions};
use crate::axis::Gains;
use crate::axis::{Axis, PerAxis};
use crate::drive::DriveParams;
use crate::profile::MachineProfile;

/// Gain offsets of one axis from `K*`, in steps of `δ0`: the gains are `K* + offset·δ0`, computed
/// afresh from the integers, so the same lattice point is the same f64 whatever path led there.
pub type Offsets = [i32; 2];

/// The candidate changes of one tuned axis: `[KP level, KF level]` pairs in level order (KP level
/// major); the change is `level·δ0`.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidates {
    /// Changes applied at `k+1` and held over the horizon (Eq. 21), in steps of `δ0`.
    pub levels: Vec<Offsets>,
    /// `Σ|level|` of each candidate, for the tie-break.
    pub level_sum: Vec<u32>,
    /// Index of the hold candidate (`δ = 0`).
    pub hold: usize,
}

impl Candidates {
    pub fn new(case: Case, levels: &[i32]) -> Self {
        let zero = levels
            .iter()
            .position(|&l| l == 0)
            .expect("validated: levels contain 0");
        let mut out = Vec::new();
        let mut level_sum = Vec::new();
        let kp_levels: &[i32] = if case == Case::Kf { &[0] } else { levels };
        let kf_levels: &[i32] = if case == Case::Kp { &[0] } else { levels };
        for &lp in kp_levels {
            for &lf in kf_levels {
                out.push([lp, lf]);
                level_sum.push(lp.unsigned_abs() + lf.unsigned_abs());
            }
        }
        let hold = match case {
            Case::Kp | Case::Kf => zero,
            Case::Both => zero * levels.len() + zero,
        };
        Candidates {
            levels: out,
            level_sum,
            hold,
        }
    }

    pub fn len(&self) -> usize {
        self.levels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }
}

/// Per-axis limits of the constraints (Eqs. 18–19) and the gain ranges (Eq. 20).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisLimits {
    /// `[V, A, J, I_max, k0·I_n]` in unit/s, unit/s², unit/s³, A, A.
    pub quantity: [f64; 5],
    pub kp_range: [f64; 2],
    pub kf_range: [f64; 2],
}

impl AxisLimits {
    pub fn new(profile: &MachineProfile, axis: Axis, k0: f64) -> Self {
        let p = &profile.axes[axis];
        AxisLimits {
            quantity: [
                p.v_max,
                p.a_max,
                p.j_max,
                p.max_current_a,
                k0 * p.nominal_current_a,
            ],
            kp_range: p.kp_range,
            kf_range: p.kf_range,
        }
    }

    /// Whether gains lie in the admissible ranges (Eq. 20).
    pub fn admits(&self, g: Gains) -> bool {
        const EPS: f64 = 1e-12;
        g.kp >= self.kp_range[0] - EPS
            && g.kp <= self.kp_range[1] + EPS
            && g.kf >= self.kf_range[0] - EPS
            && g.kf <= self.kf_range[1] + EPS
    }
}

/// Names of the constrained quantities, in [`AxisLimits::quantity`] order.
pub const QUANTITY_NAMES: [&str; 5] = [
    "velocity",
    "acceleration",
    "jerk",
    "current",
    "current_change",
];

/// The fixed part of a search: options, tuned axes, candidates and limits.
///
/// Its fields are private: a problem is made by [`Problem::new`] (which sorts and dedups the
/// tuned axes) and changed only by [`Problem::with_restart`] and [`Problem::member`], so every
/// problem holds its tuned axes once each in `[X, Y, Z, A, C]` order and candidates of its case.
#[derive(Clone, Debug)]
pub struct Problem {
    options: SearchOptions,
    /// Tuned axes in `[X, Y, Z, A, C]` order.
    tuned: Vec<Axis>,
    candidates: Candidates,
    limits: PerAxis<AxisLimits>,
    /// `K*`, the origin of the gain lattice.
    reference: PerAxis<Gains>,
    /// Lattice offsets of the restart gains (docs/model.md §12): where every segment starts and where the
    /// tuned gains return during non-cutting motion; zero (`K*`) unless set.
    restart: PerAxis<Offsets>,
    /// The drives of the models every candidate is scored on beside the machine's own
    /// (`preset: robust`, [`super::training`]); empty otherwise.
    training: Vec<PerAxis<DriveParams>>,
}

impl Problem {
    /// The drives of the training models scored beside the machine's own (empty unless
    /// `preset: robust`).
    pub fn training(&self) -> &[PerAxis<DriveParams>] {
        &self.training
    }

    /// The search options.
    pub fn options(&self) -> &SearchOptions {
        &self.options
    }

    /// The tuned axes, once each, in `[X, Y, Z, A, C]` order.
    pub fn tuned(&self) -> &[Axis] {
        &self.tuned
    }

    /// The candidate changes of one step.
    pub fn candidates(&self) -> &Candidates {
        &self.candidates
    }

    /// Every axis's constraint limits (Eqs. 18–20).
    pub fn limits(&self) -> &PerAxis<AxisLimits> {
        &self.limits
    }

    /// `K*`, the origin of the gain lattice.
    pub fn reference(&self) -> PerAxis<Gains> {
        self.reference
    }

    /// Lattice offsets of the restart gains (docs/model.md §12); zero (`K*`) unless set.
    pub fn restart(&self) -> PerAxis<Offsets> {
        self.restart
    }

    /// `tuned` is sorted into axis order; `reference` is `K*`.
    pub fn new(
        profile: &MachineProfile,
        options: &SearchOptions,
        tuned: &[Axis],
        reference: PerAxis<Gains>,
    ) -> Self {
        let mut tuned = tuned.to_vec();
        tuned.sort();
        tuned.dedup();
        Problem {
            candidates: Candidates::new(options.case, &options.levels),
            limits: PerAxis::from_fn(|a| AxisLimits::new(profile, a, options.k0)),
            options: options.clone(),
            tuned,
            reference,
            restart: PerAxis::from_fn(|_| [0, 0]),
            training: if options.preset.is_robust() {
                super::training::training_drives(profile)
            } else {
                Vec::new()
            },
        }
    }

    /// The same problem with its restart gains at `restart` (lattice offsets of tuned axes; an
    /// untuned axis stays at `K*`).
    /// A gain the case does not tune stays at `K*` too.
    pub fn with_restart(mut self, restart: PerAxis<Offsets>) -> Self {
        let case = self.options.case;
        self.restart = PerAxis::from_fn(|a| match (self.is_tuned(a), case) {
            (false, _) => [0, 0],
            (true, Case::Kp) => [restart[a][0], 0],
            (true, Case::Kf) => [0, restart[a][1]],
            (true, Case::Both) => restart[a],
        });
        self
    }

    /// The problem of one search of a portfolio ([`SearchOptions::members`]): the member's
    /// case, candidate changes (with `levels`, the changes of `both` whose other level is 0, in
    /// the same order) and objective, the same restart point, unmasked, so a gain the member
    /// does not tune stays at the restart point's value. `None` is the problem itself.
    pub fn member(&self, member: Option<Member>) -> Problem {
        let mut p = self.clone();
        if let Some(m) = member {
            p.options.case = m.case();
            p.options.objective = m.objective(&self.options);
            // One search, not a portfolio: the job's members name gains of the job's case.
            p.options.members = None;
            p.candidates = Candidates::new(m.case(), m.levels(&self.options));
        }
        p
    }

    /// The lattice offsets nearest to `gains` for every tuned axis (zero for the others).
    pub fn offsets_of(&self, gains: &PerAxis<Gains>) -> PerAxis<Offsets> {
        let d = self.options.delta0;
        PerAxis::from_fn(|a| {
            if !self.is_tuned(a) {
                return [0, 0];
            }
            let r = self.reference[a];
            [
                ((gains[a].kp - r.kp) / d).round() as i32,
                ((gains[a].kf - r.kf) / d).round() as i32,
            ]
        })
    }

    /// Whether the search returns the gains to the restart point in non-cutting motion.
    pub fn returns(&self) -> bool {
        self.options.restart != super::options::Restart::Carry
    }

    /// The gains of `axis` at lattice point `offsets`: `K* + offsets·δ0`.
    #[inline]
    pub fn gains_at(&self, axis: Axis, offsets: Offsets) -> Gains {
        let r = self.reference[axis];
        let d = self.options.delta0;
        Gains {
            kp: r.kp + offsets[0] as f64 * d,
            kf: r.kf + offsets[1] as f64 * d,
        }
    }

    /// The gains of every axis at `offsets`.
    pub fn gains(&self, offsets: &PerAxis<Offsets>) -> PerAxis<Gains> {
        PerAxis::from_fn(|a| self.gains_at(a, offsets[a]))
    }

    /// Combinations scored per step.
    pub fn combinations(&self) -> usize {
        self.candidates.len().pow(self.tuned.len() as u32)
    }

    pub fn is_tuned(&self, axis: Axis) -> bool {
        self.tuned.contains(&axis)
    }

    /// Candidate index per tuned axis of combination `index` (first tuned axis most significant,
    /// so index order is the lexicographic order of the levels).
    #[inline]
    pub fn decode(&self, mut index: usize, out: &mut [usize; 5]) {
        let n = self.candidates.len();
        for slot in (0..self.tuned.len()).rev() {
            out[slot] = index % n;
            index /= n;
        }
    }

    /// The combination index of candidate indices per tuned axis: the inverse of
    /// [`Problem::decode`].
    #[inline]
    pub fn encode(&self, picks: &[usize; 5]) -> usize {
        let n = self.candidates.len();
        picks[..self.tuned.len()]
            .iter()
            .fold(0, |index, &c| index * n + c)
    }
}

/// A stepper borrows the caller's problem ([`super::SegmentRun`]).
impl<'a> From<&'a Problem> for std::borrow::Cow<'a, Problem> {
    fn from(problem: &'a Problem) -> Self {
        std::borrow::Cow::Borrowed(problem)
    }
}

/// A stepper owns a problem made for it (a portfolio member's, searched again at a seam).
impl From<Problem> for std::borrow::Cow<'_, Problem> {
    fn from(problem: Problem) -> Self {
        std::borrow::Cow::Owned(problem)
    }
}

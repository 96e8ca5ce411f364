//! Options of the receding-horizon search (docs/model.md §8, §12), with their defaults and limits.

use crate::axis::Axis;
use crate::error::FieldError;
use serde::{Deserialize, Serialize};

/// Which gains the search tunes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Case {
    /// `KP` only (the paper's Case 1).
    Kp,
    /// `KF` only (Case 2).
    Kf,
    /// Both gains (Case 3).
    Both,
}

impl Case {
    /// Number of tuned gains per axis.
    fn gains_per_axis(self) -> usize {
        match self {
            Case::Kp | Case::Kf => 1,
            Case::Both => 2,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Case::Kp => "kp",
            Case::Kf => "kf",
            Case::Both => "both",
        }
    }
}

/// A word that names no [`Case`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownCase(pub String);

impl std::fmt::Display for UnknownCase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}` is not a case (kp, kf, both)", self.0)
    }
}

impl std::error::Error for UnknownCase {}

impl TryFrom<String> for Case {
    type Error = UnknownCase;

    fn try_from(s: String) -> Result<Self, UnknownCase> {
        [Case::Kp, Case::Kf, Case::Both]
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or(UnknownCase(s))
    }
}

/// How candidate combinations are evaluated. `separable` and `per_combination` are exact and give
/// bit-identical costs and choices; `surrogate` and `coordinate` are approximate, for problems too large to score
/// every combination (five tuned axes with `both`: 25⁵ ≈ 9.8 M per step), and a job that runs it
/// measures its gap to the exact arg-min on a window of steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvaluatorKind {
    /// `separable` where the combinations per step fit [`MAX_COMBINATIONS`], else `surrogate`;
    /// the report names the evaluator that ran.
    #[default]
    Auto,
    /// One horizon simulation per axis per own candidate; combinations scored from the
    /// per-axis responses (docs/model.md §8).
    Separable,
    /// Simulates every combination, the paper's way; the slow reference.
    PerCombination,
    /// Pairwise block-coordinate descent from holding on the separable responses: every pair of
    /// tuned axes in turn is searched exhaustively with the other axes fixed, in sweeps until no
    /// pair moves. Approximate: it can stop at a combination that no single pair improves.
    Coordinate,
    /// A pairwise-quadratic model of the contact-point offsets from the reference path, from one
    /// horizon walk per axis candidate, minimised exactly by branch and bound; its best few combinations are scored
    /// with the exact cost and the exact ranking picks among them. Approximate: the model is
    /// first-order in the axes' interaction.
    Surrogate,
}

impl EvaluatorKind {
    pub fn name(self) -> &'static str {
        match self {
            EvaluatorKind::Auto => "auto",
            EvaluatorKind::Separable => "separable",
            EvaluatorKind::PerCombination => "per_combination",
            EvaluatorKind::Coordinate => "coordinate",
            EvaluatorKind::Surrogate => "surrogate",
        }
    }

    /// The evaluator that runs for `combinations` per step.
    pub fn resolve(self, combinations: usize) -> EvaluatorKind {
        match self {
            EvaluatorKind::Auto if combinations <= MAX_COMBINATIONS => EvaluatorKind::Separable,
            EvaluatorKind::Auto => EvaluatorKind::Surrogate,
            kind => kind,
        }
    }

    /// Whether it finds the exact arg-min (and so must score every combination).
    pub fn is_exact(self) -> bool {
        matches!(
            self,
            EvaluatorKind::Separable | EvaluatorKind::PerCombination
        )
    }
}

/// What `ε_C` is measured against: by the search, the calibration, the pre-pass and the
/// headline figures alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The 6 ms polyline of the reference contact points, as the paper measures. It lies inside a
    /// curved path by its chord sag, so a schedule can bend the tool toward the chords.
    Chords,
    /// The planned path itself, at [`crate::contour::PATH_POINTS_PER_SAMPLE`] points per IPO
    /// sample (the default: docs/design/objective.md). For a program or a tool path; setpoints
    /// given directly have no path between their samples and are measured against their chords.
    #[default]
    Path,
}

impl Objective {
    pub fn name(self) -> &'static str {
        match self {
            Objective::Chords => "chords",
            Objective::Path => "path",
        }
    }
}

/// Where every cutting run that follows a long enough non-cutting stretch starts its gains
/// (docs/model.md §12): the schedule returns the tuned gains there during the stretch and holds them, so
/// the run's segment is independent of everything before it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Restart {
    /// `K*`, the job's reference gains (the REF run's gains).
    Reference,
    /// The calibrated best fixed gains (docs/model.md §9), computed in `prepare` even when the job gives
    /// its reference gains; rounded to the gain lattice `K* + n·δ0`.
    Calibrated,
    /// Where a pre-pass ends (the default): in `prepare`, before the segments, the search runs
    /// over the first cutting run from `K*` (`prepass_runs` times, each from where the last one
    /// ended), and every run restarts at the gains of the pre-pass's last cutting sample. Costs
    /// one run of search more; the gains start where a run leaves them, as with carry-over, but
    /// fixed before the segments run.
    #[default]
    Prepass,
    /// No return: gains carry over through non-cutting motion and segments are cut every
    /// `segment_steps` with a warm-up and a seam search at every boundary (the behaviour before
    /// independent segments, kept for comparison).
    Carry,
}

impl Restart {
    pub fn name(self) -> &'static str {
        match self {
            Restart::Reference => "reference",
            Restart::Calibrated => "calibrated",
            Restart::Prepass => "prepass",
            Restart::Carry => "carry",
        }
    }
}

/// How far the search looks beyond the paper's receding-horizon step (issue 12, docs/model.md §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Eq. 21 as the paper states it: each step tries every candidate change of `levels`, held
    /// over the horizon, and keeps the cheapest; one search per segment.
    Paper,
    /// A portfolio: every segment is searched several times from the same restart point (see
    /// [`Preset::members`]) and the search whose segment has the lowest mean |ε_C| is kept; the
    /// pre-pass of `restart: prepass` runs for each search, and the start from which one of them
    /// did best on the first cutting run is the restart point. Two kinds of myopia are covered:
    /// the greedy `both` search takes a `KP` move that pays within the horizon and costs more
    /// later (on `wave` with calibrated `K*` it did worse than `kf`), and a gain that must climb
    /// far moves at most `max(levels)·δ0` per sample (multi-rate: the coarse searches also try
    /// large moves, `coarse_levels`, with `δ0` near the optimum).
    #[default]
    Extended,
    /// The portfolio of `extended`, with every candidate scored on the mean of the horizon cost
    /// over the nominal model and the training models of [`super::training`] (setpoint timing
    /// half a `Tv` early and late): a gain move that pays only on the nominal model's exact
    /// timing is not taken (the surrogate evaluator, five axes with `both`, picks its few
    /// candidates on the nominal model and ranks them on the mean). Each step simulates and
    /// scores three models; a job took 1.7–2.7×
    /// `extended`'s wall time (bench/RESULTS.md); the constraints are checked on the nominal model.
    Robust,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Extended => "extended",
            Preset::Robust => "robust",
        }
    }

    /// Whether candidates are scored on the training models too.
    pub fn is_robust(self) -> bool {
        self == Preset::Robust
    }

    /// The searches each segment runs, in order of preference on a tie (`None`: the job's own
    /// case with `levels`, alone): for `both`, `both`, `kf`, `kp`, `kf_coarse`, `kp_coarse`; for
    /// `kp` or `kf`, that case with `levels` and with `coarse_levels`.
    pub fn members(self, case: Case) -> Vec<Option<Member>> {
        let members: &[Member] = match (self, case) {
            (Preset::Paper, _) => return vec![None],
            (Preset::Extended | Preset::Robust, Case::Both) => &Member::BOTH_PORTFOLIO,
            (Preset::Extended | Preset::Robust, Case::Kf) => &[Member::Kf, Member::KfCoarse],
            (Preset::Extended | Preset::Robust, Case::Kp) => &[Member::Kp, Member::KpCoarse],
        };
        members.iter().copied().map(Some).collect()
    }
}

/// One search of a portfolio ([`SearchOptions::members`]): the gains it tunes, the candidate
/// changes it tries, and what it measures `ε_C` against while it searches. Whatever it searched
/// against, the portfolio keeps a piece's search by its error against the job's `objective`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Member {
    /// Both gains, `levels`.
    Both,
    /// `KF` alone, `levels`.
    Kf,
    /// `KP` alone, `levels`.
    Kp,
    /// `KF` alone, `coarse_levels` (multi-rate).
    KfCoarse,
    /// `KP` alone, `coarse_levels` (multi-rate).
    KpCoarse,
    /// Both gains, `levels`, searched against the chords (`objective: chords`).
    BothChords,
    /// `KF` alone, `levels`, searched against the chords.
    KfChords,
    /// `KP` alone, `levels`, searched against the chords.
    KpChords,
}

impl Member {
    /// The default portfolio of `both` ([`Preset::members`]), in order of preference on a tie.
    pub const BOTH_PORTFOLIO: [Member; 5] = [
        Member::Both,
        Member::Kf,
        Member::Kp,
        Member::KfCoarse,
        Member::KpCoarse,
    ];

    /// Every member.
    pub const ALL: [Member; 8] = [
        Member::Both,
        Member::Kf,
        Member::Kp,
        Member::KfCoarse,
        Member::KpCoarse,
        Member::BothChords,
        Member::KfChords,
        Member::KpChords,
    ];

    /// The gains the member tunes.
    pub fn case(self) -> Case {
        match self {
            Member::Both | Member::BothChords => Case::Both,
            Member::Kf | Member::KfCoarse | Member::KfChords => Case::Kf,
            Member::Kp | Member::KpCoarse | Member::KpChords => Case::Kp,
        }
    }

    /// The candidate changes the member tries, in steps of `δ0`.
    pub fn levels(self, options: &SearchOptions) -> &[i32] {
        match self {
            Member::KfCoarse | Member::KpCoarse => &options.coarse_levels,
            _ => &options.levels,
        }
    }

    /// Whether the member searches against the chords whatever the job's objective (the
    /// `…_chords` members).
    pub fn is_chords(self) -> bool {
        matches!(
            self,
            Member::BothChords | Member::KfChords | Member::KpChords
        )
    }

    /// What the member's search measures `ε_C` against: the chords for the `…_chords`
    /// members, else the job's `objective`.
    pub fn objective(self, options: &SearchOptions) -> Objective {
        if self.is_chords() {
            Objective::Chords
        } else {
            options.objective
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Member::Both => "both",
            Member::Kf => "kf",
            Member::Kp => "kp",
            Member::KfCoarse => "kf_coarse",
            Member::KpCoarse => "kp_coarse",
            Member::BothChords => "both_chords",
            Member::KfChords => "kf_chords",
            Member::KpChords => "kp_chords",
        }
    }

    /// The member named `name` (as [`Member::name`] spells it).
    pub fn from_name(name: &str) -> Option<Member> {
        Member::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Whether a job of `case` may run this member: it tunes no gain the case leaves at `K*`.
    pub fn fits(self, case: Case) -> bool {
        case == Case::Both || self.case() == case
    }
}

/// Most searches a portfolio given by `members` may name.
pub const MAX_MEMBERS: usize = 8;

/// Largest horizon `N` accepted, samples.
pub const MAX_HORIZON: usize = 100;
/// Largest number of levels per gain.
pub const MAX_LEVELS: usize = 9;
/// Largest number of combinations scored per step.
pub const MAX_COMBINATIONS: usize = 2_000_000;

/// Search options; every field has the default of docs/model.md §8/§12.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchOptions {
    /// Gains tuned: `kp`, `kf` or `both`.
    pub case: Case,
    /// `paper` (Eq. 21 alone), `extended` (the best of several searches per segment) or
    /// `robust` (`extended` scored on training models too); see [`Preset`].
    pub preset: Preset,
    /// The searches of the portfolio of `preset: extended` or `robust`, in order of preference
    /// on a tie, instead of the preset's own ([`Preset::members`]); each tunes only gains of the
    /// job's `case`, and each is named once; 1 … [`MAX_MEMBERS`]. `None`: the preset's.
    pub members: Option<Vec<Member>>,
    /// Tuned axes; by default the axes that move while cutting.
    pub axes: Option<Vec<Axis>>,
    /// Horizon `N`, IPO samples (Eq. 15); 1 … 100.
    pub horizon: usize,
    /// Gain step `δ0`, in gain units (Eq. 21).
    pub delta0: f64,
    /// Candidate changes as multiples of `δ0`; must contain 0 (holding).
    pub levels: Vec<i32>,
    /// Candidate changes of the coarse (multi-rate) searches of `preset: extended`, as multiples
    /// of `δ0`: large moves for a gain far from its optimum, `δ0` near it; must contain 0.
    pub coarse_levels: Vec<i32>,
    /// Current-change limit as a share of the nominal current (Eq. 19), 0 … 1.
    pub k0: f64,
    /// `N_b`: samples behind `k` searched for the nearest reference contact point (Eq. 13).
    pub n_b: usize,
    /// Samples each chosen change is applied before the next search; 1 … N/2.
    pub receding_step: usize,
    /// Where cutting runs restart their gains after non-cutting motion (docs/model.md §12).
    pub restart: Restart,
    /// Pre-pass runs for `restart: prepass`: each searches the first cutting run from where the
    /// previous one ended, stopping early once it stops changing, and the start from which the
    /// search did best becomes the restart point (one run: `K*`); 1 … 5. Default: 3 for `kp` and
    /// `kf` (a run of their search is cheap, and a gain that must climb far needs more than one),
    /// 2 for `both` (it sits in the sequential `prepare`).
    pub prepass_runs: Option<usize>,
    /// Further starts of the calibration's multi-start check (`crate::calibrate`), where it is
    /// not exhaustive (three tuned axes, or `both` on two); 0 … 16, 0 = no check: `K*` is where
    /// coordinate descent stops. Each start costs about one more calibration descent.
    pub calibration_starts: usize,
    /// Samples a non-cutting stretch must leave between its start and an independent segment
    /// boundary, for the gains to return and the drive states to converge (docs/model.md §12); the
    /// boundary also lies `horizon + 1` samples before the next cutting sample.
    pub settle_steps: usize,
    /// Target steps per segment task (docs/model.md §12): independent runs shorter than this are merged
    /// up to it, and only a run longer than it is split inside (at inner seams).
    pub segment_steps: usize,
    /// Warm-up steps searched before a segment's first step at an inner seam (docs/model.md §12).
    pub warmup_steps: usize,
    /// A cutting run longer than this many steps is split at anchored seams into pieces of
    /// nearly equal length up to it, each a segment of its own (docs/model.md §12, "long cutting
    /// runs"); 0 = never: a long run is split at inner seams only. 0 or 1 000 … 1 000 000.
    pub anchor_every: usize,
    /// Steps before an anchored seam in which the gains return to the restart point, as in
    /// non-cutting motion, so the next piece starts from the restart prefix independently, with
    /// no warm-up and nothing searched again; 10 … 1 000. What the split costs is these steps'
    /// improvement.
    pub anchor_steps: usize,
    /// At the hand-over, search every segment whose start differs from the true stitched state
    /// again in full from the true state, never merging where the gains meet: the schedule then
    /// equals a single-segment search (slower; for comparison).
    pub reconcile: bool,
    /// How combinations are evaluated.
    pub evaluator: EvaluatorKind,
    /// What `ε_C` is measured against: `chords` (the paper's 6 ms polyline) or `path` (the
    /// planned path).
    pub objective: Objective,
    /// Steps on which an approximate evaluator is measured against the exact one, in the middle
    /// of the first cutting run (`crate::search::gap`); 0 … 200, 0 = not measured.
    /// Each costs one exhaustive step (five axes with `both`: about 9.8 M combinations).
    pub approximation_steps: usize,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            case: Case::Both,
            preset: Preset::Extended,
            members: None,
            axes: None,
            horizon: 25,
            delta0: 0.001,
            levels: vec![-2, -1, 0, 1, 2],
            coarse_levels: vec![-8, -1, 0, 1, 8],
            k0: 0.02,
            n_b: 50,
            receding_step: 1,
            restart: Restart::Prepass,
            prepass_runs: None,
            calibration_starts: 2,
            settle_steps: 50,
            segment_steps: 1000,
            warmup_steps: 100,
            anchor_every: 4000,
            anchor_steps: 100,
            reconcile: false,
            evaluator: EvaluatorKind::Auto,
            objective: Objective::default(),
            approximation_steps: 4,
        }
    }
}

impl SearchOptions {
    /// The searches each segment runs ([`Preset::members`], or `members` where the job names
    /// them); `[None]`: the job's own search alone.
    pub fn members(&self) -> Vec<Option<Member>> {
        match (&self.members, self.preset) {
            (Some(members), Preset::Extended | Preset::Robust) => {
                members.iter().copied().map(Some).collect()
            }
            _ => self.preset.members(self.case),
        }
    }

    /// Pre-pass runs of `restart: prepass` (see [`SearchOptions::prepass_runs`]).
    pub fn prepass_runs(&self) -> usize {
        self.prepass_runs.unwrap_or(match self.case {
            Case::Kp | Case::Kf => 3,
            Case::Both => 2,
        })
    }

    /// Combinations per step for `tuned_axes` axes.
    pub fn combinations(&self, tuned_axes: usize) -> usize {
        let per_axis = self.levels.len().pow(self.case.gains_per_axis() as u32);
        per_axis.saturating_pow(tuned_axes as u32)
    }

    /// Checks every option against its limits; the error names the field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(1..=MAX_HORIZON).contains(&self.horizon) {
            return Err(FieldError::new(
                "horizon",
                format!(
                    "must lie in 1 … {MAX_HORIZON} samples, got {}",
                    self.horizon
                ),
            ));
        }
        if !self.delta0.is_finite() || self.delta0 <= 0.0 || self.delta0 > 0.1 {
            return Err(FieldError::new(
                "delta0",
                format!("must lie in (0, 0.1], got {}", self.delta0),
            ));
        }
        validate_levels("levels", &self.levels)?;
        validate_levels("coarse_levels", &self.coarse_levels)?;
        if !self.k0.is_finite() || self.k0 <= 0.0 || self.k0 > 1.0 {
            return Err(FieldError::new(
                "k0",
                format!("must lie in (0, 1], got {}", self.k0),
            ));
        }
        if !(1..=10_000).contains(&self.n_b) {
            return Err(FieldError::new(
                "n_b",
                format!(
                    "must lie in 1 … 10000 samples (the contour search looks back at least one), got {}",
                    self.n_b
                ),
            ));
        }
        let max_step = (self.horizon / 2).max(1);
        if !(1..=max_step).contains(&self.receding_step) {
            return Err(FieldError::new(
                "receding_step",
                format!(
                    "must lie in 1 … {max_step} (half the horizon), got {}",
                    self.receding_step
                ),
            ));
        }
        if !(1..=1_000_000).contains(&self.segment_steps) {
            return Err(FieldError::new(
                "segment_steps",
                format!("must lie in 1 … 1000000, got {}", self.segment_steps),
            ));
        }
        if let Some(n) = self.prepass_runs.filter(|n| !(1..=5).contains(n)) {
            return Err(FieldError::new(
                "prepass_runs",
                format!("must lie in 1 … 5, got {n}"),
            ));
        }
        if self.calibration_starts > 16 {
            return Err(FieldError::new(
                "calibration_starts",
                format!("must lie in 0 … 16, got {}", self.calibration_starts),
            ));
        }
        if self.settle_steps > 100_000 {
            return Err(FieldError::new(
                "settle_steps",
                format!("must be at most 100000, got {}", self.settle_steps),
            ));
        }
        if self.approximation_steps > 200 {
            return Err(FieldError::new(
                "approximation_steps",
                format!("must lie in 0 … 200, got {}", self.approximation_steps),
            ));
        }
        if self.warmup_steps > 100_000 {
            return Err(FieldError::new(
                "warmup_steps",
                format!("must be at most 100000, got {}", self.warmup_steps),
            ));
        }
        if self.anchor_every != 0 && !(1000..=1_000_000).contains(&self.anchor_every) {
            return Err(FieldError::new(
                "anchor_every",
                format!(
                    "must be 0 or lie in 1000 … 1000000, got {}",
                    self.anchor_every
                ),
            ));
        }
        if !(10..=1000).contains(&self.anchor_steps)
            || (self.anchor_every > 0 && 4 * self.anchor_steps > self.anchor_every)
        {
            return Err(FieldError::new(
                "anchor_steps",
                format!(
                    "must lie in 10 … 1000 and be at most a quarter of anchor_every, got {}",
                    self.anchor_steps
                ),
            ));
        }
        if self.preset.is_robust() && self.evaluator == EvaluatorKind::PerCombination {
            return Err(FieldError::new(
                "evaluator",
                "per_combination scores the nominal model only; preset robust needs auto, \
                 separable, coordinate or surrogate",
            ));
        }
        if let Some(members) = &self.members {
            validate_members(members, self.case, self.preset, self.objective)?;
        }
        if let Some(axes) = &self.axes {
            if axes.is_empty() {
                return Err(FieldError::new("axes", "name at least one axis to tune"));
            }
            if (1..axes.len()).any(|i| axes[..i].contains(&axes[i])) {
                return Err(FieldError::new("axes", "an axis is named twice"));
            }
            let combos = self.combinations(axes.len());
            if combos > MAX_COMBINATIONS && self.evaluator.resolve(combos).is_exact() {
                return Err(FieldError::new("levels", combinations_over_limit(combos)));
            }
        }
        Ok(())
    }
}

/// Why an exact evaluator refuses a problem of `combos` combinations per step.
pub fn combinations_over_limit(combos: usize) -> String {
    format!(
        "{combos} combinations per step exceed the exact evaluators' limit {MAX_COMBINATIONS}; \
         use `evaluator: auto`, `surrogate` or `coordinate` (approximate, its gap to the exact search measured)"
    )
}

/// A portfolio named by the job: 1 … [`MAX_MEMBERS`] distinct members, each of the job's case,
/// with a preset that runs a portfolio; a `…_chords` member only where the job measures
/// against the path (against the chords it would repeat the member without `_chords`).
fn validate_members(
    members: &[Member],
    case: Case,
    preset: Preset,
    objective: Objective,
) -> Result<(), FieldError> {
    if preset == Preset::Paper {
        return Err(FieldError::new(
            "members",
            "preset paper runs one search per segment; name members with preset extended or robust",
        ));
    }
    if members.is_empty() || members.len() > MAX_MEMBERS {
        return Err(FieldError::new(
            "members",
            format!("needs 1 … {MAX_MEMBERS} searches, got {}", members.len()),
        ));
    }
    if let Some(i) = (1..members.len()).find(|&i| members[..i].contains(&members[i])) {
        return Err(FieldError::new(
            format!("members[{i}]"),
            format!("`{}` is named twice", members[i].name()),
        ));
    }
    if let Some(i) = members.iter().position(|m| !m.fits(case)) {
        return Err(FieldError::new(
            format!("members[{i}]"),
            format!(
                "`{}` tunes {} but the job's case is {}",
                members[i].name(),
                members[i].case().name(),
                case.name()
            ),
        ));
    }
    if let Some(i) = members.iter().position(|m| m.is_chords()) {
        if objective == Objective::Chords {
            return Err(FieldError::new(
                format!("members[{i}]"),
                format!(
                    "`{}` searches against the chords, as every search of a job with objective \
                     chords does; name it without `_chords`",
                    members[i].name()
                ),
            ));
        }
    }
    Ok(())
}

/// A set of candidate changes: 1 … `MAX_LEVELS` strictly increasing levels in −100 … 100, 0
/// among them (holding).
fn validate_levels(field: &str, levels: &[i32]) -> Result<(), FieldError> {
    if levels.is_empty() || levels.len() > MAX_LEVELS {
        return Err(FieldError::new(
            field,
            format!("needs 1 … {MAX_LEVELS} levels, got {}", levels.len()),
        ));
    }
    if !levels.windows(2).all(|w| w[0] < w[1]) {
        return Err(FieldError::new(field, "must be strictly increasing"));
    }
    if !levels.contains(&0) {
        return Err(FieldError::new(field, "must contain 0 (holding the gains)"));
    }
    if levels.iter().any(|l| l.abs() > 100) {
        return Err(FieldError::new(field, "each level must lie in −100 … 100"));
    }
    Ok(())
}

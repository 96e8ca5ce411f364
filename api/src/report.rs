//! The report of a job: what `oga-worker run` prints with `--json`, what the verify task
//! delivers, what `GET /v1/jobs/{id}/report` serves and what the job page shows. One typed
//! definition for every process that writes or reads it.

use oga_engine::axis::Axis;
use oga_engine::axis::Gains;
use oga_engine::calibrate::Calibration;
use oga_engine::contour::ErrorSummary;
use oga_engine::search::ApproximationCheck;
use oga_engine::search::{Boundary, Case, EvaluatorKind, Member, Objective, Preset, Restart};
use oga_engine::search::{Exceedances, Violation};
use oga_engine::search::{MemberError, Safeguard};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Where `K*` came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum GainsSource {
    /// Calibrated on the paper's grid (docs/model.md §9).
    Calibrated,
    /// Given by the job (`reference_gains`).
    Job,
}

impl GainsSource {
    pub fn as_str(self) -> &'static str {
        match self {
            GainsSource::Calibrated => "calibrated",
            GainsSource::Job => "job",
        }
    }
}

/// The planned trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySummary {
    pub samples: usize,
    pub cutting_samples: usize,
    /// s.
    pub duration_s: f64,
    /// Reference tool-tip path, mm.
    pub path_length_mm: f64,
    #[schema(value_type = Vec<String>)]
    pub moving_axes: Vec<Axis>,
    /// What the planner made of the tool path: how far the planned path lies from the
    /// programmed points, its rests and their causes, programmed against planned time; absent
    /// for setpoints given directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub plan: Option<oga_engine::plan::PlanSummary>,
}

/// Summary of |ε_C| over the cutting samples, µm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ContourMetrics {
    pub mean_abs_um: f64,
    pub rms_um: f64,
    pub max_abs_um: f64,
    pub p95_abs_um: f64,
    /// Mean tool-tip tracking error `e_t`, µm.
    pub tracking_mean_um: f64,
}

/// The true stitched run of the schedule (the same contour fields as [`ContourMetrics`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct OgaMetrics {
    pub mean_abs_um: f64,
    pub rms_um: f64,
    pub max_abs_um: f64,
    pub p95_abs_um: f64,
    pub tracking_mean_um: f64,
    /// `100·(REF − OGA)/REF` of mean |ε_C|.
    pub improvement_pct: f64,
    /// Samples where a quantity exceeds its limit *and* what holding the gains gives (docs/model.md §7),
    /// found by checking the true stitched run. 0 by construction: the search and the hand-over
    /// admit no such change; this count is the check.
    pub violations: usize,
    /// The first violations, if any.
    #[schema(value_type = Vec<Object>)]
    pub violation_samples: Vec<Violation>,
    /// Samples over a limit at all (allowed where holding was no better), per quantity.
    #[schema(value_type = Object)]
    pub limit_exceedances: Exceedances,
}

impl OgaMetrics {
    /// The contour fields.
    pub fn contour(&self) -> ContourMetrics {
        ContourMetrics {
            mean_abs_um: self.mean_abs_um,
            rms_um: self.rms_um,
            max_abs_um: self.max_abs_um,
            p95_abs_um: self.p95_abs_um,
            tracking_mean_um: self.tracking_mean_um,
        }
    }
}

/// `ε_C` against the planned path itself, resampled between the IPO samples: with `objective:
/// path` (the default) the headline's own figures, with `chords` the check beside the 6 ms
/// polyline the search minimised. The polyline's chord sag is of the size of sub-µm results, so
/// this is the figure to quote for them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DenseMetrics {
    /// Points of the resampled path per IPO sample.
    pub points_per_sample: usize,
    /// Chord sag of the 6 ms reference contact polyline over the cutting samples, µm: how far
    /// the polyline lies inside the path's curves.
    #[schema(value_type = Object)]
    pub chord_sag: ErrorSummary,
    /// REF's |ε_C| against the path, µm.
    #[serde(rename = "ref")]
    #[schema(value_type = Object)]
    pub reference: ErrorSummary,
    /// OGA's |ε_C| against the path, µm.
    #[schema(value_type = Object)]
    pub oga: ErrorSummary,
    /// `100·(REF − OGA)/REF` of mean |ε_C| against the path.
    pub improvement_pct: f64,
    /// With `objective: path`, the paper's measure as a secondary line: REF and OGA against the
    /// 6 ms polyline. Absent with `objective: chords`, whose headline is that figure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chords: Option<ChordFigures>,
}

/// REF's and OGA's mean |ε_C| against the 6 ms reference contact polyline, µm, and the
/// improvement there, %.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ChordFigures {
    pub ref_mean_abs_um: f64,
    pub oga_mean_abs_um: f64,
    pub improvement_pct: f64,
}

/// What a stored report without `search.objective` was measured against: it was written before
/// the option existed, when every search measured against the 6 ms chords. Every report written
/// since names its objective.
fn objective_before_the_option() -> Objective {
    Objective::Chords
}

/// How the search ran.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SearchMetrics {
    #[schema(value_type = String)]
    pub case: Case,
    /// `paper`, `extended` (the best of several searches per segment) or `robust` (`extended`
    /// with every candidate scored on the mean over the nominal and the training models,
    /// docs/model.md §16).
    #[schema(value_type = String)]
    pub preset: Preset,
    /// Searches run per segment: with `extended`, 5 for `both` (`both`, `kf`, `kp`,
    /// `kf_coarse`, `kp_coarse`) and 2 for `kp` or `kf` (with `levels` and `coarse_levels`),
    /// unless the job names its `members`; with `paper`, 1.
    pub searches_per_segment: usize,
    /// With a portfolio (`extended`, `robust`): its searches, in order of preference on a tie;
    /// empty without one (`paper`). Reports from before the field leave it out, and their
    /// portfolio was the preset's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(value_type = Vec<String>)]
    pub members: Vec<Member>,
    #[schema(value_type = Vec<String>)]
    pub tuned_axes: Vec<Axis>,
    /// The evaluator that ran for the job's own case (`auto` resolved): `separable`,
    /// `per_combination` or `coordinate`.
    #[schema(value_type = String)]
    pub evaluator: EvaluatorKind,
    /// What every `ε_C` of this report (and of the search) is measured against: `chords` (the
    /// 6 ms polyline) or `path` (the planned path; then the "on the path" figures are the
    /// headline's). Reports from before the option measured against the chords, and read so.
    #[serde(default = "objective_before_the_option")]
    #[schema(value_type = String)]
    pub objective: Objective,
    /// With an approximate evaluator: its measured gap to the exact search on a window of steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub approximation: Option<ApproximationCheck>,
    pub horizon: usize,
    pub receding_step: usize,
    /// Search steps of every search, kept or not, warm-ups and seam searches included.
    pub steps: usize,
    pub combinations_per_step: usize,
    /// Combinations scored per searched step (return steps score none).
    pub scored_mean_per_step: f64,
    pub discarded_total: u64,
    pub threads: usize,
    /// s.
    pub elapsed_s: f64,
}

/// The restart point and what it alone gives (docs/model.md §12).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RestartMetrics {
    /// `prepass`, `reference` (`K*`), `calibrated` or `carry`.
    #[schema(value_type = String)]
    pub kind: Restart,
    /// The restart gains of the tuned axes.
    #[schema(value_type = Object)]
    pub gains: BTreeMap<String, Gains>,
    /// How the restart gains were found, when they are calibrated.
    #[schema(value_type = Option<Object>)]
    pub calibration: Option<Calibration>,
    /// With `restart: prepass`: the first cutting run's mean |ε_C| as searched from each start
    /// (`K*`, then where each pre-pass run ended), µm, where the plan has anchored seams the
    /// whole part's with each start held, µm, and the start chosen (0: `K*`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub prepass: Option<oga_engine::search::PrepassOutcome>,
    /// Mean |ε_C| of the whole trajectory held at the restart gains, µm, and the improvement over
    /// REF it gives alone, so the schedule's own share stays visible.
    pub held_mean_abs_um: f64,
    pub held_improvement_pct: f64,
}

/// The segments and their boundaries (docs/model.md §12).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SegmentMetrics {
    /// Segment searches (tasks): with a portfolio, every search of every piece, kept or not; the
    /// pieces are `per_segment`.
    pub count: usize,
    /// Target steps per segment (`search.segment_steps`).
    pub steps_per_segment: usize,
    pub warmup_steps: usize,
    pub reconcile: bool,
    /// Boundaries independent by construction.
    pub independent_boundaries: usize,
    /// Seams inside long cutting runs where the gains returned to the restart point over the
    /// `anchor_steps` before them (`search.anchor_every`): independent like the above, at the
    /// price of those steps' improvement.
    #[serde(default)]
    pub anchored_seams: usize,
    #[serde(default)]
    pub anchor_steps: usize,
    /// Boundaries inside a cutting run (or every boundary with `restart: carry`).
    pub inner_seams: usize,
    /// Share of the steps in segments that start at sample 0 or at an independent boundary and
    /// were kept as searched (no warm-up, nothing searched again), 0 … 1.
    pub independent_share: f64,
    /// Warm-up steps searched before inner seams (work done twice by construction).
    pub warmup_steps_searched: usize,
    /// Samples searched again from the true state at the boundaries (verify's sequential work).
    pub seam_steps: usize,
    /// Whole pieces with a cutting sample, each checked against `K*` held on it
    /// (docs/model.md §12); measured.
    #[serde(default)]
    pub safeguarded: usize,
    /// Of those, the pieces where the search lost to `K*` held, which keep `K*` held; measured.
    #[serde(default)]
    pub fallbacks: usize,
    /// Largest residual at an independent boundary: position difference between the restart
    /// prefix and the true stitched state, nm (nrad for rotary axes); measured.
    pub max_independent_residual_nm: Option<f64>,
    /// The same at the anchored seams; measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_anchored_residual_nm: Option<f64>,
    pub per_segment: Vec<SegmentReport>,
}

/// One segment: its boundary, what the hand-over did there, and mean |ε_C| of REF and OGA.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SegmentReport {
    pub index: usize,
    pub start: usize,
    pub end: usize,
    #[schema(value_type = String)]
    pub boundary: Boundary,
    pub warmup: usize,
    /// Samples searched again from the true state in this segment.
    pub steps_searched_again: usize,
    /// Position difference between the segment's own start state and the true stitched state,
    /// nm (nrad); `None` for the first segment, which starts from the true state.
    pub residual_nm: Option<f64>,
    /// Largest gain difference at the start, in steps of `δ0`.
    pub gain_gap_steps: i32,
    /// Whether the segment's own choices were kept from some sample on.
    pub merged: bool,
    pub ref_mean_abs_um: f64,
    pub oga_mean_abs_um: f64,
    /// With a portfolio: the search kept for this segment (`both`, `kf`, `kp`, `kf_coarse`,
    /// `kp_coarse`, `both_chords`, `kf_chords` or `kp_chords`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<String>)]
    pub member: Option<Member>,
    /// With a portfolio: every search of this segment and its mean |ε_C| on the segment's
    /// cutting samples as searched, µm; the lowest is kept.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[schema(value_type = Vec<Object>)]
    pub searches: Vec<MemberError>,
    /// A whole piece: its search and `K*` held measured on its cutting samples, and which it
    /// keeps (docs/model.md §12).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub safeguard: Option<Safeguard>,
}

/// The report of a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Report {
    pub job: Option<String>,
    pub machine: String,
    pub trajectory: TrajectorySummary,
    /// When the trajectory is a program: the words its reader applied beyond plain moves (arcs,
    /// frames, dwells, …) and those it accepted without effect, each with its count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub program: Option<oga_engine::program::Notes>,
    /// `K*` of every axis.
    #[schema(value_type = Object)]
    pub reference_gains: BTreeMap<String, Gains>,
    pub reference_gains_source: GainsSource,
    #[schema(value_type = Option<Object>)]
    pub calibration: Option<Calibration>,
    /// REF: the whole trajectory with `K*`.
    #[serde(rename = "ref")]
    pub reference: ContourMetrics,
    /// Samples of REF over a limit, per quantity.
    #[schema(value_type = Object)]
    pub ref_limit_exceedances: Exceedances,
    pub oga: OgaMetrics,
    pub search: SearchMetrics,
    pub restart: RestartMetrics,
    pub segments: SegmentMetrics,
    /// `ε_C` against the planned path resampled between the samples; `None` for a trajectory
    /// given as setpoints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dense: Option<DenseMetrics>,
    /// The schedule and `K*` replayed on perturbed models (inertia ±10 %, friction ±20 %,
    /// current-loop lag ±20 %; `engine::robustness`): the improvement a real machine that
    /// differs from its profile would keep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub robustness: Option<oga_engine::robustness::Robustness>,
    /// The schedule and `K*` replayed on held-out models of another structure (an independent
    /// simulator, another current delay, Stribeck friction, a slower velocity loop, encoder
    /// quantisation, lost motion; `engine::heldout`), which no search scores on: what to expect
    /// on the machine; with each model's floor (every motor exactly on its setpoint) and the
    /// share of what each model allows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub held_out: Option<oga_engine::heldout::HeldOut>,
    /// How much the schedule's gains move, per tuned axis: reversals of direction per second
    /// and total variation against the range (`engine::activity`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    #[schema(value_type = Object)]
    pub gain_activity: BTreeMap<String, oga_engine::activity::GainActivity>,
    /// Wall times of `prepare`, `search` and `verify`, s (in a distributed run the verify task's
    /// own; the job row has the wall time of the whole job).
    pub elapsed_s: BTreeMap<String, f64>,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let gains: Vec<String> = self
            .search
            .tuned_axes
            .iter()
            .filter_map(|a| {
                let g = self.reference_gains.get(a.name())?;
                Some(format!("{a} {:.2}/{:.2}", g.kp, g.kf))
            })
            .collect();
        writeln!(f, "job          {}", self.job.as_deref().unwrap_or("-"))?;
        if let Some(plan) = &self.trajectory.plan {
            writeln!(f, "{plan}")?;
        }
        writeln!(
            f,
            "K* (KP/KF)   {} ({})",
            gains.join(", "),
            self.reference_gains_source.as_str()
        )?;
        writeln!(
            f,
            "search       case {}, preset {}{}, {} steps, {} combinations/step, {} evaluator, ε_C against the {}, {:.1} s on {} threads",
            self.search.case.name(),
            self.search.preset.name(),
            self.kept_searches(),
            self.search.steps,
            self.search.combinations_per_step,
            self.search.evaluator.name(),
            self.search.objective.name(),
            self.search.elapsed_s,
            self.search.threads
        )?;
        if let Some(c) = &self.search.approximation {
            writeln!(
                f,
                "approximate  {} vs {} on {} steps from k = {}: {} choices differ, {:.2} % of the \
                 exact reduction missed (mean gap {:.3e} mm², max {:.3e}); {:.0} vs {:.0} scored/step",
                c.evaluator.name(),
                c.exact.name(),
                c.steps,
                c.from_step,
                c.differing_choices,
                c.missed_reduction_pct,
                c.mean_gap_mm2,
                c.max_gap_mm2,
                c.scored_per_step[0],
                c.scored_per_step[1]
            )?;
        }
        writeln!(
            f,
            "restart      {} (held there alone: {:.3} µm, {:.1} %)",
            self.restart.kind.name(),
            self.restart.held_mean_abs_um,
            self.restart.held_improvement_pct
        )?;
        writeln!(
            f,
            "             |ε_C| mean    rms       max       p95  (µm)"
        )?;
        let row = |name: &str, m: &ContourMetrics| {
            format!(
                "{name:<12} {:9.3} {:9.3} {:9.3} {:9.3}",
                m.mean_abs_um, m.rms_um, m.max_abs_um, m.p95_abs_um
            )
        };
        writeln!(f, "{}", row("REF", &self.reference))?;
        writeln!(f, "{}", row("OGA", &self.oga.contour()))?;
        writeln!(f, "improvement  {:.2} %", self.oga.improvement_pct)?;
        if let Some(d) = &self.dense {
            let measured = match self.search.objective {
                Objective::Chords => "the 6 ms polyline above",
                Objective::Path => "the figures above are these; the 6 ms polyline",
            };
            writeln!(
                f,
                "on the path  REF {:.3}, OGA {:.3} µm mean |ε_C|: {:.2} % against the planned path at \
                 {} points per sample ({measured} sags by up to {:.3}, {:.3} µm mean)",
                d.reference.mean_abs_um,
                d.oga.mean_abs_um,
                d.improvement_pct,
                d.points_per_sample,
                d.chord_sag.max_abs_um,
                d.chord_sag.mean_abs_um
            )?;
            if let Some(c) = &d.chords {
                writeln!(
                    f,
                    "on chords    REF {:.3}, OGA {:.3} µm mean |ε_C|: {:.2} % against the 6 ms polyline \
                     (the paper's measure)",
                    c.ref_mean_abs_um, c.oga_mean_abs_um, c.improvement_pct
                )?;
            }
        }
        if let Some(h) = &self.held_out {
            write!(
                f,
                "held out     on {} models no search scores on: worst {:.2} % ({}), median {:.2} %, \
                 {:.0} % of the nominal kept",
                h.cases.len(),
                h.worst_pct,
                h.worst_variant,
                h.median_pct,
                100.0 * h.worst_share,
            )?;
            if let Some(p) = &h.worst_share_of_possible {
                write!(
                    f,
                    "; {:.0} % of what each model allows (lowest: {})",
                    100.0 * p.share,
                    p.variant
                )?;
            }
            writeln!(f)?;
            if let Some((floor, ceiling)) = h.worst_ceiling() {
                writeln!(
                    f,
                    "             the worst model's floor, {floor:.3} µm with every motor on its \
                     setpoint: perfect tracking would show {ceiling:.2} % there"
                )?;
            }
        }
        if !self.gain_activity.is_empty() {
            let axes: Vec<String> = self
                .gain_activity
                .iter()
                .map(|(axis, a)| {
                    format!(
                        "{} KP {:.1}/s TV {:.2} of {:.2}, KF {:.1}/s TV {:.2} of {:.2}",
                        axis.to_uppercase(),
                        a.kp.reversals_per_s,
                        a.kp.total_variation,
                        a.kp.range,
                        a.kf.reversals_per_s,
                        a.kf.total_variation,
                        a.kf.range
                    )
                })
                .collect();
            writeln!(
                f,
                "gain moves   reversals per second, total variation (TV) of range: {}",
                axes.join("; ")
            )?;
        }
        if let Some(r) = &self.robustness {
            writeln!(
                f,
                "robustness   on {} perturbed models: worst {:.2} % ({}), median {:.2} %, \
                 {:.0} % of the nominal kept; most harmful: {}",
                r.cases.len(),
                r.worst_pct,
                r.worst_case,
                r.median_pct,
                100.0 * r.worst_share,
                r.most_harmful
            )?;
        }
        let s = &self.segments;
        write!(
            f,
            "constraints  {} violations (checked on the true run); {} segments ({} independent \
             boundaries, {} anchored seams, {} inner seams), {} samples searched again; {} of {} \
             whole pieces keep K* held (the search lost on them)",
            self.oga.violations,
            s.count,
            s.independent_boundaries,
            s.anchored_seams,
            s.inner_seams,
            s.seam_steps,
            s.fallbacks,
            s.safeguarded
        )
    }
}

impl Report {
    /// With several searches per segment: how many pieces kept each search, in the portfolio's
    /// member order; empty with one search per segment.
    pub fn kept_per_search(&self) -> Vec<(Member, usize)> {
        let pieces = &self.segments.per_segment;
        let members = if self.search.members.is_empty() {
            self.search.preset.members(self.search.case)
        } else {
            self.search.members.iter().copied().map(Some).collect()
        };
        members
            .into_iter()
            .flatten()
            .map(|m| (m, pieces.iter().filter(|s| s.member == Some(m)).count()))
            .collect()
    }

    /// ` (kept: both 6, kf 4)` with several searches per segment, else empty.
    fn kept_searches(&self) -> String {
        let kept: Vec<String> = self
            .kept_per_search()
            .into_iter()
            .filter(|&(_, n)| n > 0)
            .map(|(c, n)| format!("{} {n}", c.name()))
            .collect();
        if kept.is_empty() {
            String::new()
        } else {
            format!(" (kept: {})", kept.join(", "))
        }
    }
}

//! What the planner made of a tool path (docs/model.md §10): how far the planned path lies from the
//! programmed points, where and why the machine stops, and where the planned time exceeds the
//! programmed one and what bounds it.

use super::fit::Deviation;
use super::time_law::{BlockPlan, Bound};
use super::toolpath::{PathTolerance, StopCause};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A move is slow when it takes this much longer than programmed.
pub const SLOW_MOVE_SHARE: f64 = 0.10;
/// A slowdown inside a block below this share of the programmed feed is a near stop.
pub const NEAR_STOP_SHARE: f64 = 0.05;
/// Most stops and slow moves listed one by one.
pub const LISTED: usize = 20;

/// What the planner made of a tool path.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSummary {
    /// The tolerance the path was fitted within; absent, the path goes through every point.
    pub tolerance: Option<PathTolerance>,
    /// How far the planned path lies from the programmed points: measured at every point with a
    /// tolerance, 0 by construction without one.
    pub deviation: PathDeviation,
    /// Rests between blocks, by cause (every block is planned rest to rest).
    pub stops: BTreeMap<StopCause, usize>,
    /// The first [`LISTED`] rests, in order.
    pub stop_list: Vec<PlannedStop>,
    /// Slowdowns inside blocks below [`NEAR_STOP_SHARE`] of the programmed feed: where the
    /// machine nearly stops although the program asks for none.
    pub near_stops: usize,
    /// Samples of feed moves along the tool axis (plunges, retracts within
    /// [`crate::tool::MIN_TILT_DEG`] of it): no contact point, so not counted as cutting.
    pub plunge_samples: usize,
    /// Motion at the programmed feeds (every chord at its move's feed; `G93`: `1/F` per move)
    /// and as planned, s; dwells and rests excluded.
    pub programmed_s: f64,
    pub planned_s: f64,
    /// The same for the cutting moves only, s.
    pub programmed_cutting_s: f64,
    pub planned_cutting_s: f64,
    /// Moves that take more than [`SLOW_MOVE_SHARE`] longer than programmed.
    pub slow_moves: SlowMoves,
}

/// Distance of the planned path from the programmed points.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathDeviation {
    /// Tool tip, µm.
    pub max_um: f64,
    pub mean_um: f64,
    /// Tool axis, degrees.
    pub max_orientation_deg: f64,
    pub mean_orientation_deg: f64,
    /// Programmed points measured (0 without a tolerance).
    pub points: usize,
}

impl From<&Deviation> for PathDeviation {
    fn from(d: &Deviation) -> Self {
        let n = d.points.max(1) as f64;
        PathDeviation {
            max_um: 1e3 * d.max_mm,
            mean_um: 1e3 * d.sum_mm / n,
            max_orientation_deg: d.max_rad.to_degrees(),
            mean_orientation_deg: (d.sum_rad / n).to_degrees(),
            points: d.points,
        }
    }
}

/// One rest of the planned motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannedStop {
    /// The IPO sample where the motion comes to rest.
    pub sample: usize,
    /// The program line of the last move before it, when the path was read from a program.
    pub line: Option<u32>,
    pub cause: StopCause,
}

/// Moves slower than programmed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlowMoves {
    /// Slow moves, and every move.
    pub count: usize,
    pub moves: usize,
    /// Planned time beyond the programmed one over the slow moves, s.
    pub extra_s: f64,
    /// Slow moves by what bounds them: `acceleration` (the move is too short, or too near a
    /// rest or a change of feed, to run at its feed), `AXIS velocity|acceleration|jerk` (that
    /// axis's limit along the path's curvature), `sampled check` (the check of the sampled
    /// setpoints lowered the feed there).
    pub by_limit: BTreeMap<String, usize>,
    /// The [`LISTED`] slowest, by the time they lose.
    pub slowest: Vec<SlowMove>,
}

/// One slow move.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlowMove {
    /// The program line of the move, when known.
    pub line: Option<u32>,
    /// s.
    pub programmed_s: f64,
    pub planned_s: f64,
    pub limit: String,
}

/// One planned block as the summary needs it.
pub(super) struct BlockRecord {
    /// Chord length where each move ends, its programmed feed (mm/s) and line.
    pub ends: Vec<f64>,
    pub feeds: Vec<f64>,
    pub lines: Vec<Option<u32>>,
    pub cause: StopCause,
}

/// Summarises a plan: `origin` gives each sample's block and chord length (`usize::MAX` at
/// rest), `first` each block's first sample (its start at rest).
pub(super) fn summarise(
    tolerance: Option<PathTolerance>,
    deviation: &Deviation,
    records: &[BlockRecord],
    blocks: &[BlockPlan],
    origin: &[(usize, f64)],
    first: &[usize],
    ts: f64,
) -> PlanSummary {
    let mut summary = PlanSummary {
        tolerance,
        deviation: PathDeviation::from(deviation),
        stops: BTreeMap::new(),
        stop_list: Vec::new(),
        near_stops: 0,
        plunge_samples: 0,
        programmed_s: 0.0,
        planned_s: 0.0,
        programmed_cutting_s: 0.0,
        planned_cutting_s: 0.0,
        slow_moves: SlowMoves::default(),
    };
    let mut slow: Vec<SlowMove> = Vec::new();
    for (b, (record, block)) in records.iter().zip(blocks).enumerate() {
        // The block's samples: its start at rest, then its time law.
        let start = first[b];
        let mut end = start + 1;
        while end < origin.len() && origin[end].0 == b {
            end += 1;
        }
        let s_at = |k: usize| if k == start { 0.0 } else { origin[k].1 };
        // Time at chord length `x`, s, interpolated between the samples around it.
        let mut k = start;
        let mut time_at = |x: f64| -> f64 {
            while k + 1 < end && s_at(k + 1) < x {
                k += 1;
            }
            if k + 1 >= end {
                return (end - 1 - start) as f64 * ts;
            }
            let (s0, s1) = (s_at(k), s_at(k + 1));
            let f = if s1 > s0 { (x - s0) / (s1 - s0) } else { 1.0 };
            ((k - start) as f64 + f.clamp(0.0, 1.0)) * ts
        };
        let mut t_prev = 0.0;
        let mut s_prev = 0.0;
        for (i, &s_end) in record.ends.iter().enumerate() {
            let programmed = (s_end - s_prev) / record.feeds[i];
            let t = time_at(s_end);
            let planned = t - t_prev;
            summary.programmed_s += programmed;
            summary.planned_s += planned;
            if block.cutting {
                summary.programmed_cutting_s += programmed;
                summary.planned_cutting_s += planned;
            }
            summary.slow_moves.moves += 1;
            if planned > (1.0 + SLOW_MOVE_SHARE) * programmed {
                let limit = block.bound_over(s_prev, s_end, (s_end - s_prev) / planned);
                slow.push(SlowMove {
                    line: record.lines[i],
                    programmed_s: programmed,
                    planned_s: planned,
                    limit: limit.map_or_else(|| "acceleration".into(), Bound::name),
                });
            }
            t_prev = t;
            s_prev = s_end;
        }
        // Near stops: runs of samples inside the block slower than the share of their feed,
        // the ramps at the block's two ends excepted.
        let slow_sample: Vec<bool> = (start + 1..end)
            .map(|k| {
                let v = (s_at(k) - s_at(k - 1)) / ts;
                v < NEAR_STOP_SHARE * block.feeds.of_move_at(s_at(k))
            })
            .collect();
        let mut runs = 0;
        let mut inside = false;
        for (j, &is_slow) in slow_sample.iter().enumerate() {
            if is_slow && !inside {
                runs += 1;
            }
            inside = is_slow;
            if j + 1 == slow_sample.len() && is_slow {
                runs -= 1; // the ramp into the block's end
            }
        }
        if slow_sample.first() == Some(&true) {
            runs -= 1; // the ramp out of the block's start
        }
        summary.near_stops += runs.max(0) as usize;
        *summary.stops.entry(record.cause).or_default() += 1;
        if summary.stop_list.len() < LISTED {
            summary.stop_list.push(PlannedStop {
                sample: end - 1,
                line: record.lines.last().copied().flatten(),
                cause: record.cause,
            });
        }
    }
    let moves = &mut summary.slow_moves;
    moves.count = slow.len();
    for m in &slow {
        moves.extra_s += m.planned_s - m.programmed_s;
        *moves.by_limit.entry(m.limit.clone()).or_default() += 1;
    }
    slow.sort_by(|a, b| (b.planned_s - b.programmed_s).total_cmp(&(a.planned_s - a.programmed_s)));
    slow.truncate(LISTED);
    moves.slowest = slow;
    summary
}

impl std::fmt::Display for PlanSummary {
    /// Three lines: the path's distance from the program, the time, the rests.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let d = &self.deviation;
        match &self.tolerance {
            Some(t) => writeln!(
                f,
                "path         fitted within {:.1} µm, {:.3}°: {:.2} µm max, {:.2} µm mean, {:.4}° max \
                 from the {} programmed points (measured)",
                1e3 * t.position_mm,
                t.orientation_deg,
                d.max_um,
                d.mean_um,
                d.max_orientation_deg,
                d.points
            )?,
            None => writeln!(
                f,
                "path         through every programmed point (0 µm by construction)"
            )?,
        }
        let m = &self.slow_moves;
        let limits: Vec<String> = m.by_limit.iter().map(|(k, n)| format!("{k} {n}")).collect();
        writeln!(
            f,
            "time         programmed {:.2} s (cutting {:.2}), planned {:.2} s (cutting {:.2}); {} of {} \
             moves >{:.0} % slower (+{:.2} s){}{}",
            self.programmed_s,
            self.programmed_cutting_s,
            self.planned_s,
            self.planned_cutting_s,
            m.count,
            m.moves,
            100.0 * SLOW_MOVE_SHARE,
            m.extra_s,
            if limits.is_empty() { "" } else { ": " },
            limits.join(", ")
        )?;
        let stops: Vec<String> = self
            .stops
            .iter()
            .map(|(c, n)| format!("{} {n}", c.name()))
            .collect();
        write!(
            f,
            "stops        {}: {}; near stops inside blocks {}; {} plunge samples not counted as cutting",
            self.stops.values().sum::<usize>(),
            stops.join(", "),
            self.near_stops,
            self.plunge_samples
        )
    }
}

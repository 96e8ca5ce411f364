//! Feedrate planner: CL tool path + programmed feed → axis setpoints at `Ts` (docs/model.md §10).
//!
//! Each block of the tool path (a cutting pass or a non-cutting link) is planned rest to rest:
//! 1. IKT of every pose with branch continuity (or the block's own machine axes); a cubic spline
//!    `q(s)` of the axis positions over the tool-tip chord length `s`, with end curvatures from
//!    the data, stands in for the CNC's spline interpolation (`spline`).
//! 2. A feed-limit curve on a fine grid in `s`: the programmed feed and, per axis, `V/|q'|`,
//!    `√(A/|q''|)`, `∛(J/|q'''|)` with a share of each limit kept for the tangential terms.
//! 3. Forward and backward passes in the `(s, ṡ)` plane with the tangential acceleration bound.
//! 4. A moving-average (FIR) filter of the time law `s(t)`, which bounds jerk and keeps the tool
//!    exactly on the path because `s(t)` is filtered, not the axes (`time_law`).
//! 5. The setpoints are checked by backward differences at `Ts` ([`limits`]); where a limit is
//!    exceeded the feed-limit curve is lowered locally (and, if that does not help, the
//!    tangential bounds) and the block is planned again.
//!
//! The planner refuses with an error, never an abort, a path whose fine grid or time law would
//! exceed its bounds ([`MAX_SAMPLES`]); [`Toolpath::validate`] refuses most such paths up front.

mod fit;
mod limits;
mod spline;
mod summary;
mod time_law;
mod toolpath;

pub use limits::{check_limits, limits, Kinematic, KinematicLimits, LimitViolation};
pub use summary::{PathDeviation, PlanSummary, PlannedStop, SlowMove, SlowMoves};
pub use toolpath::{
    pose_of, PathTolerance, StopCause, Toolpath, ToolpathBlock, FEED_RANGE_MM_MIN, MAX_DWELL_S,
    MAX_SAMPLES,
};

use crate::axis::Axis;
use crate::error::FieldError;
use crate::kinematics::{fkt_joints, ikt, Joints, Pose};
use crate::profile::MachineProfile;
use fit::Deviation;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use spline::JointSpline;
use summary::BlockRecord;
use time_law::{BlockPlan, Feeds, Tangential};

/// Setpoints at `Ts` with the cutting flag and the programmed feed of each sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannedTrajectory {
    /// Axis setpoints `[X, Y, Z, A, C]` per IPO sample (mm, rad).
    pub setpoints: Vec<Joints>,
    /// Whether each sample belongs to a cutting block.
    pub cutting: Vec<bool>,
    /// Programmed feed of the block of each sample, mm/s.
    pub programmed_feed_mm_s: Vec<f64>,
    /// Planning passes needed (1 when the first plan met every limit).
    pub iterations: usize,
    /// How far the path lies from the programmed points, its rests and its timing.
    pub summary: PlanSummary,
}

/// A fitted path rests where the tool-tip direction turns by more than this, degrees.
pub const CORNER_STOP_DEG: f64 = 45.0;
/// A fitted path is held to the programmed lines next to turns sharper than this, degrees.
pub const CORNER_DENSE_DEG: f64 = 10.0;

/// Most planning passes before the planner gives up.
const MAX_ITERATIONS: usize = 80;

/// Plans a tool path on a machine: every axis V/A/J limit holds on the output (backward
/// differences at `Ts`), both ends are at rest, and the programmed feed is reached where the
/// limits allow.
pub fn plan(
    profile: &MachineProfile,
    toolpath: &Toolpath,
) -> Result<PlannedTrajectory, FieldError> {
    plan_blocks(profile, toolpath).map(|p| p.trajectory)
}

/// The path [`plan`] moves along, `per_sample` points per IPO sample: point `k·per_sample` is
/// setpoint `k`, the points between lie on the block's spline at evenly spaced `s` between the
/// two samples' (at rest, repeats). The 6 ms polyline of the setpoints cuts the path's curves
/// by its chord sag; this is the path itself, to measure contour errors finer than that.
pub fn dense_path(
    profile: &MachineProfile,
    toolpath: &Toolpath,
    per_sample: usize,
) -> Result<Vec<Joints>, FieldError> {
    Ok(plan_blocks(profile, toolpath)?.dense(per_sample.max(1)))
}

/// A plan with what it was made of: the blocks and, per sample, its block and `s` (block
/// `usize::MAX` at rest).
struct Planned {
    trajectory: PlannedTrajectory,
    blocks: Vec<BlockPlan>,
    origin: Vec<(usize, f64)>,
}

impl Planned {
    fn dense(&self, per_sample: usize) -> Vec<Joints> {
        let q = &self.trajectory.setpoints;
        let mut out = Vec::with_capacity((q.len() - 1) * per_sample + 1);
        out.push(q[0]);
        for (q_k, w) in q.iter().skip(1).zip(self.origin.windows(2)) {
            let ((previous, s_previous), (b, s)) = (w[0], w[1]);
            if b != usize::MAX {
                // A block's first sample starts from `s = 0`, where the previous one ended.
                let s0 = if previous == b { s_previous } else { 0.0 };
                let spline = &self.blocks[b].spline;
                out.extend(
                    (1..per_sample)
                        .map(|j| spline.eval(s0 + (s - s0) * j as f64 / per_sample as f64)[0]),
                );
            } else {
                out.extend(std::iter::repeat_n(*q_k, per_sample - 1));
            }
            out.push(*q_k);
        }
        out
    }
}

/// The points of one block as the planner parameterises them: chord length of the tool tip
/// (degrees of rotation for a move that only turns the tool), axis positions, the programmed
/// pose, the programmed feed of the move into each point (mm/s) and its program line.
#[derive(Default)]
struct BlockPoints {
    s: Vec<f64>,
    q: Vec<Joints>,
    poses: Vec<Pose>,
    feeds: Vec<f64>,
    lines: Vec<Option<u32>>,
}

impl BlockPoints {
    /// Appends a point; `false` for a repeated pose, which adds nothing.
    fn push(
        &mut self,
        table: f64,
        joints: Joints,
        pose: Pose,
        feed: f64,
        line: Option<u32>,
    ) -> bool {
        let step = match self.q.last() {
            None => 0.0,
            Some(last) => {
                let step = move_length(table, last, &joints);
                if step == 0.0 {
                    return false;
                }
                step
            }
        };
        self.s.push(self.s.last().map_or(0.0, |v| v + step));
        self.q.push(joints);
        self.poses.push(pose);
        self.feeds.push(feed);
        self.lines.push(line);
        true
    }

    fn len(&self) -> usize {
        self.q.len()
    }

    /// The points `from ..= to`, their chord length counted from `from`.
    fn slice(&self, from: usize, to: usize) -> BlockPoints {
        let s0 = self.s[from];
        BlockPoints {
            s: self.s[from..=to].iter().map(|s| s - s0).collect(),
            q: self.q[from..=to].to_vec(),
            poses: self.poses[from..=to].to_vec(),
            feeds: self.feeds[from..=to].to_vec(),
            lines: self.lines[from..=to].to_vec(),
        }
    }

    /// The unit tool-tip direction of the chord into point `i`, if the tip moves.
    fn direction_into(&self, i: usize) -> Option<Vector3<f64>> {
        let d = self.poses[i].cl - self.poses[i - 1].cl;
        let n = d.norm();
        (n >= 1e-9).then(|| d / n)
    }

    /// The turn of the tool-tip direction at interior point `i`, degrees (0 where the tip
    /// rests on either side).
    fn turn_deg(&self, i: usize) -> f64 {
        match (self.direction_into(i), self.direction_into(i + 1)) {
            (Some(a), Some(b)) => b.dot(&a).clamp(-1.0, 1.0).acos().to_degrees(),
            _ => 0.0,
        }
    }

    /// The pieces between the corners where the tool-tip direction turns by more than
    /// [`CORNER_STOP_DEG`]: no smooth path within a tolerance of a few micrometres rounds them
    /// faster than a crawl, so the machine rests there and the corner is cut exactly.
    fn pieces(&self, _table: f64) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        let mut from = 0;
        for i in 1..self.len() - 1 {
            if self.turn_deg(i) > CORNER_STOP_DEG {
                out.push((from, i));
                from = i;
            }
        }
        out.push((from, self.len() - 1));
        out
    }

    /// The points with more on the chords next to each corner sharper than [`CORNER_DENSE_DEG`],
    /// at `4·tol`, `8·tol`, … from the corner up to half the chord, on the programmed line
    /// (tool tip and axes interpolated linearly): a spline through points a chord apart would
    /// bulge between them at a corner, far from the programmed lines; the inserted points hold
    /// it to them within the tolerance.
    fn densified(&self, tolerance: &PathTolerance) -> BlockPoints {
        let n = self.len();
        let corner: Vec<bool> = (0..n)
            .map(|i| i > 0 && i + 1 < n && self.turn_deg(i) > CORNER_DENSE_DEG)
            .collect();
        if !corner.iter().any(|&c| c) {
            return self.slice(0, n - 1);
        }
        let mut out = BlockPoints::default();
        let first = 4.0 * tolerance.position_mm;
        for i in 0..n {
            if i > 0 {
                // Distances from the chord's start where points are inserted, increasing.
                let length = self.s[i] - self.s[i - 1];
                let mut at: Vec<f64> = Vec::new();
                let mut d = first;
                while d < length / 2.0 {
                    if corner[i - 1] {
                        at.push(d);
                    }
                    if corner[i] {
                        at.push(length - d);
                    }
                    d *= 2.0;
                }
                at.sort_by(f64::total_cmp);
                for x in at {
                    let t = x / length;
                    let lerp = |a: f64, b: f64| a + (b - a) * t;
                    let (q0, q1) = (&self.q[i - 1], &self.q[i]);
                    let (p0, p1) = (&self.poses[i - 1], &self.poses[i]);
                    out.s.push(self.s[i - 1] + x);
                    out.q.push(std::array::from_fn(|ax| lerp(q0[ax], q1[ax])));
                    out.poses.push(Pose {
                        cl: p0.cl + (p1.cl - p0.cl) * t,
                        u: (p0.u + (p1.u - p0.u) * t).normalize(),
                    });
                    out.feeds.push(self.feeds[i]);
                    out.lines.push(self.lines[i]);
                }
            }
            out.s.push(self.s[i]);
            out.q.push(self.q[i]);
            out.poses.push(self.poses[i]);
            out.feeds.push(self.feeds[i]);
            out.lines.push(self.lines[i]);
        }
        out
    }

    /// The programmed feed of each move, by the chord length where it ends.
    fn feeds(&self, constant: Option<f64>) -> Feeds {
        match constant {
            Some(f) => Feeds::Constant(f),
            None => Feeds::PerMove {
                ends: self.s[1..].to_vec(),
                feeds: self.feeds[1..].to_vec(),
            },
        }
    }
}

/// The length of a move between two machine positions as the planner parameterises it: the
/// tool tip's chord in the workpiece (from the FKT of the axes, so that given axes and solved
/// ones plan alike), mm; for a move that only turns the tool about its tip, its largest rotary
/// angle in degrees, so that a feed reads as degrees per minute, as CNCs read it for
/// rotary-only moves; 0 for a repeated pose.
pub fn move_length(table_height: f64, from: &Joints, to: &Joints) -> f64 {
    let chord = (fkt_joints(table_height, to).cl - fkt_joints(table_height, from).cl).norm();
    if chord >= 1e-9 {
        return chord;
    }
    let turn = (to[3] - from[3]).abs().max((to[4] - from[4]).abs());
    if turn < 1e-12 {
        0.0
    } else {
        turn.to_degrees()
    }
}

fn plan_blocks(profile: &MachineProfile, toolpath: &Toolpath) -> Result<Planned, FieldError> {
    toolpath.validate_for(profile.ipo_period_s)?;
    let table = profile.table_height_mm;
    let lim = limits(profile);
    let lim_rows: [[f64; 3]; 5] = Axis::ALL.map(|a| lim[a]);
    let ts = profile.ipo_period_s;
    let fine_per_ipo = profile.position_cycles_per_ipo();
    // A fitted path is planned as a CNC plans a program: tangential bounds per cell, since one
    // block holds a whole section of the program.
    let tangential = match toolpath.tolerance {
        Some(_) => Tangential::Local,
        None => Tangential::Block,
    };

    // 1. Joint splines per block, with IKT branch continuity across blocks.
    let mut prev_ac = (0.0, 0.0);
    let mut blocks = Vec::new();
    let mut records = Vec::new();
    let mut deviation = Deviation::default();
    // Samples of rest before the first planned block and after each planned one: a block's
    // dwell, and that of a block without motion, follow the motion before them.
    let dwell_samples = |s: f64| (s / ts - 1e-9).ceil().max(0.0) as usize;
    let mut leading_rest = 0;
    let mut rests: Vec<usize> = Vec::new();
    let mut start: Option<Joints> = None;
    for (b, block) in toolpath.blocks.iter().enumerate() {
        let mut points = BlockPoints::default();
        // A block starts where the machine is: the previous block's last pose, if it differs
        // (a CNC moves there in a straight line, as it would for the first G1 of a block).
        let previous = (b > 0).then(|| {
            let prev = &toolpath.blocks[b - 1];
            let last = prev.poses.len() - 1;
            (prev.point(last), 0.0, prev.lines.as_ref().map(|l| l[last]))
        });
        let own = (0..block.poses.len()).map(|i| {
            let line = block.lines.as_ref().map(|l| l[i]);
            (block.point(i), block.feed_into(i) / 60.0, line)
        });
        for ((p, given), feed, line) in previous.into_iter().chain(own) {
            let pose = pose_of(p);
            let joints = match given {
                Some(q) => *q,
                None => ikt(table, &pose, prev_ac),
            };
            prev_ac = (joints[3], joints[4]);
            points.push(table, joints, pose, feed, line);
        }
        start.get_or_insert(points.q[0]);
        let cause = match block.stop {
            Some(c) => c,
            None if b + 1 == toolpath.blocks.len() => StopCause::ProgramEnd,
            None => StopCause::BlockEnd,
        };
        if points.len() >= 2 {
            let constant = block
                .feeds_mm_min
                .is_none()
                .then(|| block.feed_mm_min / 60.0);
            // A fitted block rests at its corners beyond the tolerance: each piece between them
            // is fitted and planned rest to rest.
            let pieces = match &toolpath.tolerance {
                None => vec![(0, points.len() - 1)],
                Some(_) => points.pieces(table),
            };
            let count = pieces.len();
            for (i, (from, to)) in pieces.into_iter().enumerate() {
                let piece = points.slice(from, to);
                let spline = match &toolpath.tolerance {
                    None => JointSpline::new(piece.s.clone(), piece.q.clone()),
                    Some(tolerance) => {
                        let dense = piece.densified(tolerance);
                        let f = fit::fit(table, &dense.s, &dense.q, &dense.poses, tolerance);
                        deviation.add(&f.deviation);
                        f.spline
                    }
                };
                let planned = BlockPlan::new(
                    spline,
                    block.cutting,
                    piece.feeds(constant),
                    &lim_rows,
                    tangential,
                )
                .map_err(|e| FieldError::new(format!("blocks[{b}]"), e.message))?;
                blocks.push(planned);
                let last = i + 1 == count;
                records.push(BlockRecord {
                    ends: piece.s[1..].to_vec(),
                    feeds: piece.feeds[1..].to_vec(),
                    lines: piece.lines[1..].to_vec(),
                    cause: if last { cause } else { StopCause::Corner },
                });
                rests.push(if last {
                    dwell_samples(block.dwell_s)
                } else {
                    0
                });
            }
        } else {
            *rests.last_mut().unwrap_or(&mut leading_rest) += dwell_samples(block.dwell_s);
        }
    }
    let start = start.expect("validated: at least one pose");

    // 2. Plan, check, repair.
    let mut iterations = 0;
    let mut tangential_cuts = vec![0usize; blocks.len()];
    loop {
        iterations += 1;
        let mut out = PlannedTrajectory {
            setpoints: vec![start],
            cutting: vec![blocks.first().is_some_and(|b| b.cutting)],
            programmed_feed_mm_s: vec![blocks.first().map_or(0.0, |b| b.feeds.of_move_at(0.0))],
            iterations,
            summary: PlanSummary::default(),
        };
        let mut first = Vec::with_capacity(blocks.len());
        let mut sample_origin = vec![(usize::MAX, 0.0)];
        let rest = |out: &mut PlannedTrajectory, origin: &mut Vec<_>, samples: usize| {
            let q = *out.setpoints.last().expect("starts with the start");
            for _ in 0..samples {
                out.setpoints.push(q);
                out.cutting.push(false);
                out.programmed_feed_mm_s.push(0.0);
                origin.push((usize::MAX, 0.0));
            }
        };
        if leading_rest + rests.iter().sum::<usize>() > MAX_SAMPLES {
            return Err(FieldError::new(
                "blocks",
                format!("the dwells exceed {MAX_SAMPLES} samples"),
            ));
        }
        rest(&mut out, &mut sample_origin, leading_rest);
        for (b, block) in blocks.iter().enumerate() {
            let law = block
                .time_law(ts, fine_per_ipo)
                .map_err(|e| FieldError::new(format!("blocks[{b}]"), e.message))?;
            if out.setpoints.len() + law.len() > MAX_SAMPLES {
                return Err(FieldError::new(
                    "blocks",
                    format!("the planned motion exceeds {MAX_SAMPLES} samples"),
                ));
            }
            first.push(out.setpoints.len() - 1);
            for &s in law.iter().skip(1) {
                out.setpoints.push(block.spline.eval(s)[0]);
                out.cutting.push(block.cutting);
                out.programmed_feed_mm_s.push(block.feeds.of_move_at(s));
                sample_origin.push((b, s));
            }
            rest(&mut out, &mut sample_origin, rests[b]);
        }
        let violations = check_limits(&out.setpoints, ts, &lim);
        if violations.is_empty() {
            // A move along the tool axis (a plunge, a retract) has no contact point (Eq. 5):
            // its samples do not count as cutting.
            let mut plunges = 0;
            for (k, &(b, s)) in sample_origin.iter().enumerate() {
                if b != usize::MAX && out.cutting[k] && blocks[b].plunges_at(table, s) {
                    out.cutting[k] = false;
                    plunges += 1;
                }
            }
            out.summary = summary::summarise(
                toolpath.tolerance,
                &deviation,
                &records,
                &blocks,
                &sample_origin,
                &first,
                ts,
            );
            out.summary.plunge_samples = plunges;
            return Ok(Planned {
                trajectory: out,
                blocks,
                origin: sample_origin,
            });
        }
        if iterations >= MAX_ITERATIONS {
            let v = &violations[0];
            return Err(FieldError::new(
                "trajectory",
                format!(
                    "the planner could not meet the {} limit of axis {} at sample {} \
                     ({:.4} > {:.4}) after {MAX_ITERATIONS} passes",
                    v.quantity.name(),
                    v.axis,
                    v.sample,
                    v.value,
                    v.limit
                ),
            ));
        }
        // Lower each offending neighbourhood once per pass, whatever the number of violations.
        let mut masks: Vec<Vec<bool>> = blocks
            .iter()
            .map(|b| vec![false; b.feed_limit.len()])
            .collect();
        for v in &violations {
            let (b, s) = sample_origin[v.sample];
            if b != usize::MAX {
                let radius = 1.0 + blocks[b].feeds.max() * 4.0 * ts;
                blocks[b].mark_near(s, radius, &mut masks[b]);
            }
        }
        for ((block, mask), cuts) in blocks.iter_mut().zip(&masks).zip(&mut tangential_cuts) {
            if mask.iter().any(|&m| m) {
                block.lower_feed_limit(mask);
                *cuts += 1;
                if *cuts % 4 == 0 {
                    block.lower_tangential(mask);
                }
            }
        }
    }
}

//! Feedrate planner: CL tool path + programmed feed → axis setpoints at `Ts` (DESIGN §10).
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

pub mod limits;
mod spline;
mod time_law;
pub mod toolpath;

pub use limits::{check_limits, limits, Kinematic, KinematicLimits, LimitViolation};
pub use toolpath::{
    pose_of, Toolpath, ToolpathBlock, FEED_RANGE_MM_MIN, MAX_COORDINATE_MM, MAX_DWELL_S,
    MAX_SAMPLES,
};

use crate::axis::Axis;
use crate::kinematics::{fkt_joints, ikt, Joints};
use crate::profile::{FieldError, MachineProfile};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use spline::JointSpline;
use time_law::BlockPlan;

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
}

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

fn plan_blocks(profile: &MachineProfile, toolpath: &Toolpath) -> Result<Planned, FieldError> {
    toolpath.validate_for(profile.ipo_period_s)?;
    let table = profile.table_height_mm;
    let lim = limits(profile);
    let lim_rows: [[f64; 3]; 5] = Axis::ALL.map(|a| lim[a]);
    let ts = profile.ipo_period_s;
    let fine_per_ipo = profile.position_cycles_per_ipo();

    // 1. Joint splines per block, with IKT branch continuity across blocks.
    let mut prev_ac = (0.0, 0.0);
    let mut blocks = Vec::new();
    // Samples of rest before the first planned block and after each planned one: a block's
    // dwell, and that of a block without motion, follow the motion before them.
    let dwell_samples = |s: f64| (s / ts - 1e-9).ceil().max(0.0) as usize;
    let mut leading_rest = 0;
    let mut rests: Vec<usize> = Vec::new();
    let mut start: Option<Joints> = None;
    for (b, block) in toolpath.blocks.iter().enumerate() {
        let mut s = Vec::new();
        let mut q: Vec<Joints> = Vec::new();
        let mut last_cl: Option<Vector3<f64>> = None;
        // A block starts where the machine is: the previous block's last pose, if it differs
        // (a CNC moves there in a straight line, as it would for the first G1 of a block).
        let previous = (b > 0).then(|| {
            let prev = &toolpath.blocks[b - 1];
            prev.point(prev.poses.len() - 1)
        });
        let points = (0..block.poses.len()).map(|i| block.point(i));
        for (p, given) in previous.into_iter().chain(points) {
            let joints = match given {
                Some(q) => *q,
                None => ikt(table, &pose_of(p), prev_ac),
            };
            prev_ac = (joints[3], joints[4]);
            // Chords from the FKT of the axes, so given axes and solved ones plan alike.
            let cl = fkt_joints(table, &joints).cl;
            let chord = last_cl.map_or(0.0, |c: Vector3<f64>| (cl - c).norm());
            if last_cl.is_some() && chord < 1e-9 {
                continue; // a repeated pose adds nothing
            }
            s.push(s.last().map_or(0.0, |v| v + chord));
            q.push(joints);
            last_cl = Some(cl);
        }
        start.get_or_insert(q[0]);
        if q.len() >= 2 {
            let spline = JointSpline::new(s, q);
            let feed = block.feed_mm_min / 60.0;
            let planned = BlockPlan::new(spline, block.cutting, feed, &lim_rows)
                .map_err(|e| FieldError::new(format!("blocks[{b}]"), e.message))?;
            blocks.push(planned);
            rests.push(dwell_samples(block.dwell_s));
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
            programmed_feed_mm_s: vec![blocks.first().map_or(0.0, |b| b.feed)],
            iterations,
        };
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
            for &s in law.iter().skip(1) {
                out.setpoints.push(block.spline.eval(s)[0]);
                out.cutting.push(block.cutting);
                out.programmed_feed_mm_s.push(block.feed);
                sample_origin.push((b, s));
            }
            rest(&mut out, &mut sample_origin, rests[b]);
        }
        let violations = check_limits(&out.setpoints, ts, &lim);
        if violations.is_empty() {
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
                let radius = 1.0 + blocks[b].feed * 4.0 * ts;
                blocks[b].mark_near(s, radius, &mut masks[b]);
            }
        }
        for ((block, mask), cuts) in blocks.iter_mut().zip(&masks).zip(&mut tangential_cuts) {
            if mask.iter().any(|&m| m) {
                for (v, _) in block.feed_limit.iter_mut().zip(mask).filter(|(_, &m)| m) {
                    *v *= 0.95;
                }
                *cuts += 1;
                if *cuts % 4 == 0 {
                    block.tangential_acc *= 0.85;
                    block.tangential_jerk *= 0.85;
                }
            }
        }
    }
}

//! Feedrate planner: CL tool path + programmed feed → axis setpoints at `Ts` (DESIGN §10).
//!
//! Each block of the tool path (a cutting pass or a non-cutting link) is planned rest to rest:
//! 1. IKT of every pose with branch continuity; a natural cubic spline `q(s)` of the axis
//!    positions over the tool-tip chord length `s` stands in for the CNC's spline interpolation.
//! 2. A feed-limit curve on a fine grid in `s`: the programmed feed and, per axis, `V/|q'|`,
//!    `√(A/|q''|)`, `∛(J/|q'''|)` with a share of each limit kept for the tangential terms.
//! 3. Forward and backward passes in the `(s, ṡ)` plane with the tangential acceleration bound.
//! 4. A moving-average (FIR) filter of the time law `s(t)`, which bounds jerk and keeps the tool
//!    exactly on the path because `s(t)` is filtered, not the axes.
//! 5. The setpoints are checked by backward differences at `Ts`; where a limit is exceeded the
//!    feed-limit curve is lowered locally (and, if that does not help, the tangential bounds) and
//!    the block is planned again.

use crate::axis::Axis;
use crate::kinematics::{fkt_joints, ikt, Joints, Pose};
use crate::profile::{FieldError, MachineProfile};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A CL tool path as a CAM post-processor writes it, in the workpiece frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Toolpath {
    /// Blocks, each planned rest to rest; a block starts where the previous one ended.
    pub blocks: Vec<ToolpathBlock>,
}

/// One block of a tool path: consecutive poses at one programmed feed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolpathBlock {
    /// Whether the tool cuts along this block (link and rapid moves do not).
    pub cutting: bool,
    /// Programmed tool-tip feed, mm/min.
    pub feed_mm_min: f64,
    /// Poses `[x, y, z, i, j, k]`: tool tip in mm and tool axis (normalised by the planner).
    pub poses: Vec<[f64; 6]>,
    /// Machine axes `[X, Y, Z, A, C]` (mm, rad) of each pose, when a program gives them (G-code):
    /// the planner then uses them as they are instead of solving the IKT, so the program's own
    /// rotary branch is kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<Vec<Joints>>,
}

impl ToolpathBlock {
    /// A block of CL poses only.
    pub fn new(cutting: bool, feed_mm_min: f64, poses: Vec<[f64; 6]>) -> Self {
        ToolpathBlock {
            cutting,
            feed_mm_min,
            poses,
            joints: None,
        }
    }

    /// Pose `i` with its machine axes, when given.
    fn point(&self, i: usize) -> (&[f64; 6], Option<&Joints>) {
        (&self.poses[i], self.joints.as_ref().map(|j| &j[i]))
    }
}

impl Toolpath {
    /// Checks the shape of the path; errors name the block and pose.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.blocks.is_empty() {
            return Err(FieldError::new("blocks", "the tool path has no block"));
        }
        for (b, block) in self.blocks.iter().enumerate() {
            let at = |f: &str| format!("blocks[{b}].{f}");
            if !block.feed_mm_min.is_finite() || block.feed_mm_min <= 0.0 {
                return Err(FieldError::new(
                    at("feed_mm_min"),
                    format!(
                        "must be a positive feed in mm/min, got {}",
                        block.feed_mm_min
                    ),
                ));
            }
            if block.poses.is_empty() {
                return Err(FieldError::new(
                    at("poses"),
                    "a block needs at least one pose",
                ));
            }
            if let Some(joints) = &block.joints {
                if joints.len() != block.poses.len() {
                    return Err(FieldError::new(
                        at("joints"),
                        format!(
                            "has {} entries for {} poses",
                            joints.len(),
                            block.poses.len()
                        ),
                    ));
                }
                for (i, q) in joints.iter().enumerate() {
                    if let Some(v) = q.iter().find(|v| !v.is_finite()) {
                        return Err(FieldError::new(
                            at(&format!("joints[{i}]")),
                            format!("values must be finite numbers, got {v}"),
                        ));
                    }
                }
            }
            for (i, p) in block.poses.iter().enumerate() {
                if let Some(v) = p.iter().find(|v| !v.is_finite()) {
                    return Err(FieldError::new(
                        at(&format!("poses[{i}]")),
                        format!("values must be finite numbers, got {v}"),
                    ));
                }
                if (p[3] * p[3] + p[4] * p[4] + p[5] * p[5]).sqrt() < 1e-9 {
                    return Err(FieldError::new(
                        at(&format!("poses[{i}]")),
                        "the tool axis (i, j, k) must not be zero",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The pose of `[x, y, z, i, j, k]`, with the tool axis normalised.
pub fn pose_of(p: &[f64; 6]) -> Pose {
    Pose {
        cl: Vector3::new(p[0], p[1], p[2]),
        u: Vector3::new(p[3], p[4], p[5]).normalize(),
    }
}

/// Setpoints at `Ts` with the cutting flag and the programmed feed of each sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// Share of each axis limit granted to the path-geometry terms (`q'ṡ`, `q''ṡ²`, `q'''ṡ³`).
const GEOMETRY_SHARE: [f64; 3] = [1.0, 0.9, 0.9];
/// Share of each axis limit granted to the tangential terms (`q's̈`, `q's⃛`).
const TANGENTIAL_SHARE: [f64; 2] = [0.5, 0.3];
/// Fine-grid spacing of the feed-limit curve, mm.
const GRID_MM: f64 = 0.02;
/// Most planning passes before the planner gives up.
const MAX_ITERATIONS: usize = 80;

/// A natural cubic spline of the five axis positions over a parameter `s`.
#[derive(Clone, Debug)]
struct JointSpline {
    s: Vec<f64>,
    q: Vec<Joints>,
    /// Second derivatives at the knots.
    m: Vec<Joints>,
}

impl JointSpline {
    fn new(s: Vec<f64>, q: Vec<Joints>) -> Self {
        let n = s.len();
        let mut m = vec![[0.0; 5]; n];
        if n > 2 {
            // End curvatures from the second divided differences of the first and last three
            // knots; a natural spline's zero end curvature would inflate q''' near the ends.
            let second_difference = |i: usize| -> Joints {
                let (h0, h1) = (s[i + 1] - s[i], s[i + 2] - s[i + 1]);
                std::array::from_fn(|ax| {
                    2.0 * ((q[i + 2][ax] - q[i + 1][ax]) / h1 - (q[i + 1][ax] - q[i][ax]) / h0)
                        / (h0 + h1)
                })
            };
            m[0] = second_difference(0);
            m[n - 1] = second_difference(n - 3);
            // Thomas algorithm for the interior curvatures, all axes at once; the known end
            // curvatures move to the right-hand side.
            let mut c_prime = vec![0.0; n];
            let mut d_prime = vec![[0.0; 5]; n];
            for i in 1..n - 1 {
                let h0 = s[i] - s[i - 1];
                let h1 = s[i + 1] - s[i];
                let a = if i == 1 { 0.0 } else { h0 / 6.0 };
                let c = if i == n - 2 { 0.0 } else { h1 / 6.0 };
                let denom = (h0 + h1) / 3.0 - a * c_prime[i - 1];
                c_prime[i] = c / denom;
                for ax in 0..5 {
                    let mut rhs = (q[i + 1][ax] - q[i][ax]) / h1 - (q[i][ax] - q[i - 1][ax]) / h0;
                    if i == 1 {
                        rhs -= h0 / 6.0 * m[0][ax];
                    }
                    if i == n - 2 {
                        rhs -= h1 / 6.0 * m[n - 1][ax];
                    }
                    d_prime[i][ax] = (rhs - a * d_prime[i - 1][ax]) / denom;
                }
            }
            for i in (1..n - 1).rev() {
                for ax in 0..5 {
                    let next = if i == n - 2 { 0.0 } else { m[i + 1][ax] };
                    m[i][ax] = d_prime[i][ax] - c_prime[i] * next;
                }
            }
        }
        JointSpline { s, q, m }
    }

    fn length(&self) -> f64 {
        *self.s.last().expect("spline has knots")
    }

    fn interval(&self, x: f64) -> usize {
        match self.s.binary_search_by(|v| v.total_cmp(&x)) {
            Ok(i) => i.min(self.s.len() - 2),
            Err(i) => i.clamp(1, self.s.len() - 1) - 1,
        }
    }

    /// Position and the first three derivatives with respect to `s` at `x`.
    #[allow(clippy::needless_range_loop)] // four outputs indexed by the same axis
    fn eval(&self, x: f64) -> [Joints; 4] {
        let i = self.interval(x);
        let (x0, x1) = (self.s[i], self.s[i + 1]);
        let h = x1 - x0;
        let (a, b) = (x1 - x, x - x0);
        let mut out = [[0.0; 5]; 4];
        for ax in 0..5 {
            let (y0, y1) = (self.q[i][ax], self.q[i + 1][ax]);
            let (m0, m1) = (self.m[i][ax], self.m[i + 1][ax]);
            let c0 = y0 / h - m0 * h / 6.0;
            let c1 = y1 / h - m1 * h / 6.0;
            out[0][ax] = m0 * a * a * a / (6.0 * h) + m1 * b * b * b / (6.0 * h) + c0 * a + c1 * b;
            out[1][ax] = -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - c0 + c1;
            out[2][ax] = (m0 * a + m1 * b) / h;
            out[3][ax] = (m1 - m0) / h;
        }
        out
    }
}

/// Axis limits `[V, A, J]` of the five axes.
fn limits(profile: &MachineProfile) -> [[f64; 3]; 5] {
    Axis::ALL.map(|a| {
        let p = &profile.axes[a];
        [p.v_max, p.a_max, p.j_max]
    })
}

/// One block being planned.
struct BlockPlan {
    spline: JointSpline,
    cutting: bool,
    feed: f64,
    /// Fine grid in `s`: spacing and the feed-limit curve, mm/s.
    ds: f64,
    feed_limit: Vec<f64>,
    tangential_acc: f64,
    tangential_jerk: f64,
}

impl BlockPlan {
    fn new(spline: JointSpline, cutting: bool, feed: f64, lim: &[[f64; 3]; 5]) -> Self {
        let length = spline.length();
        let cells = ((length / GRID_MM).ceil() as usize).max(8);
        let ds = length / cells as f64;
        let mut max_slope = [0.0_f64; 5];
        let feed_limit = (0..=cells)
            .map(|i| {
                let d = spline.eval(ds * i as f64);
                let mut v = feed;
                for ax in 0..5 {
                    let [vm, am, jm] = lim[ax];
                    max_slope[ax] = max_slope[ax].max(d[1][ax].abs());
                    v = v
                        .min(GEOMETRY_SHARE[0] * vm / d[1][ax].abs())
                        .min((GEOMETRY_SHARE[1] * am / d[2][ax].abs()).sqrt())
                        .min((GEOMETRY_SHARE[2] * jm / d[3][ax].abs()).cbrt());
                }
                v
            })
            .collect();
        let mut tangential_acc = f64::INFINITY;
        let mut tangential_jerk = f64::INFINITY;
        for ax in 0..5 {
            if max_slope[ax] > 0.0 {
                tangential_acc =
                    tangential_acc.min(TANGENTIAL_SHARE[0] * lim[ax][1] / max_slope[ax]);
                tangential_jerk =
                    tangential_jerk.min(TANGENTIAL_SHARE[1] * lim[ax][2] / max_slope[ax]);
            }
        }
        // Balance acceleration against the length of the jerk-limiting filter `2·a/j`.
        let tangential_acc = tangential_acc.min((tangential_jerk * feed).sqrt());
        BlockPlan {
            spline,
            cutting,
            feed,
            ds,
            feed_limit,
            tangential_acc,
            tangential_jerk,
        }
    }

    /// The arc-length samples `s(k·Ts)` of the planned time law, starting and ending at rest.
    fn time_law(&self, ts: f64, fine_per_ipo: usize) -> Vec<f64> {
        let n = self.feed_limit.len();
        let a = self.tangential_acc;
        let two_a_ds = 2.0 * a * self.ds;
        let mut v = self.feed_limit.clone();
        v[0] = 0.0;
        v[n - 1] = 0.0;
        for i in 1..n {
            v[i] = v[i].min((v[i - 1] * v[i - 1] + two_a_ds).sqrt());
        }
        for i in (0..n - 1).rev() {
            v[i] = v[i].min((v[i + 1] * v[i + 1] + two_a_ds).sqrt());
        }
        // s(t) on a fine time grid, constant acceleration within each grid cell.
        let dt = ts / fine_per_ipo as f64;
        let mut s_fine = vec![0.0];
        let mut t_cell_start = 0.0;
        let mut t = dt;
        for i in 0..n - 1 {
            let (v0, v1) = (v[i], v[i + 1]);
            let duration = 2.0 * self.ds / (v0 + v1);
            let acc = (v1 * v1 - v0 * v0) / (2.0 * self.ds);
            while t < t_cell_start + duration {
                let tau = t - t_cell_start;
                s_fine.push(self.ds * i as f64 + v0 * tau + 0.5 * acc * tau * tau);
                t += dt;
            }
            t_cell_start += duration;
        }
        let length = self.spline.length();
        s_fine.push(length);
        // Moving average of s(t): jerk ≤ 2·a/T with T = 2·a/j.
        let taps = ((2.0 * a / self.tangential_jerk / dt).ceil() as usize).max(1);
        let total = s_fine.len() + taps - 1;
        let mut filtered = Vec::with_capacity(total + fine_per_ipo);
        let mut sum = 0.0;
        for i in 0..total {
            sum += *s_fine.get(i).unwrap_or(&length);
            if i >= taps {
                sum -= s_fine[i - taps];
            }
            filtered.push((sum / taps as f64).clamp(0.0, length));
        }
        *filtered.last_mut().expect("non-empty") = length;
        while (filtered.len() - 1) % fine_per_ipo != 0 {
            filtered.push(length);
        }
        filtered.into_iter().step_by(fine_per_ipo).collect()
    }

    /// Marks the feed-limit cells within `radius_mm` of `s` in `mask`.
    fn mark_near(&self, s: f64, radius_mm: f64, mask: &mut [bool]) {
        let lo = ((s - radius_mm) / self.ds).floor().max(0.0) as usize;
        let hi = (((s + radius_mm) / self.ds).ceil() as usize).min(self.feed_limit.len() - 1);
        mask[lo..=hi].fill(true);
    }
}

/// Plans a tool path on a machine: every axis V/A/J limit holds on the output (backward
/// differences at `Ts`), both ends are at rest, and the programmed feed is reached where the
/// limits allow.
pub fn plan(
    profile: &MachineProfile,
    toolpath: &Toolpath,
) -> Result<PlannedTrajectory, FieldError> {
    toolpath.validate()?;
    let table = profile.table_height_mm;
    let lim = limits(profile);
    let ts = profile.ipo_period_s;
    let fine_per_ipo = profile.position_cycles_per_ipo();

    // 1. Joint splines per block, with IKT branch continuity across blocks.
    let mut prev_ac = (0.0, 0.0);
    let mut blocks = Vec::new();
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
            blocks.push(BlockPlan::new(
                spline,
                block.cutting,
                block.feed_mm_min / 60.0,
                &lim,
            ));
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
        for (b, block) in blocks.iter().enumerate() {
            for &s in block.time_law(ts, fine_per_ipo).iter().skip(1) {
                out.setpoints.push(block.spline.eval(s)[0]);
                out.cutting.push(block.cutting);
                out.programmed_feed_mm_s.push(block.feed);
                sample_origin.push((b, s));
            }
        }
        let violations = check_limits(&out.setpoints, ts, &lim);
        if violations.is_empty() {
            return Ok(out);
        }
        if iterations >= MAX_ITERATIONS {
            let v = &violations[0];
            return Err(FieldError::new(
                "trajectory",
                format!(
                    "the planner could not meet the {} limit of axis {} at sample {} \
                     ({:.4} > {:.4}) after {MAX_ITERATIONS} passes",
                    ["velocity", "acceleration", "jerk"][v.quantity],
                    Axis::ALL[v.axis],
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

/// A sample where an axis exceeds a kinematic limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LimitViolation {
    pub sample: usize,
    pub axis: usize,
    /// 0 velocity, 1 acceleration, 2 jerk.
    pub quantity: usize,
    pub value: f64,
    pub limit: f64,
}

/// Every sample where a backward difference at `Ts` of the setpoints exceeds its limit
/// (`lim[axis] = [V, A, J]`).
pub fn check_limits(setpoints: &[Joints], ts: f64, lim: &[[f64; 3]; 5]) -> Vec<LimitViolation> {
    let mut out = Vec::new();
    for axis in 0..5 {
        let (mut v_prev, mut a_prev) = (0.0, 0.0);
        for k in 1..setpoints.len() {
            let v = (setpoints[k][axis] - setpoints[k - 1][axis]) / ts;
            let a = (v - v_prev) / ts;
            let j = (a - a_prev) / ts;
            for (quantity, value) in [v, a, j].into_iter().enumerate() {
                let limit = lim[axis][quantity];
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

/// Axis limits of a profile in the order used by [`check_limits`].
pub fn axis_limits(profile: &MachineProfile) -> [[f64; 3]; 5] {
    limits(profile)
}

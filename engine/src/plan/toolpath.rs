//! The CL tool path a job gives (DESIGN §10): blocks of poses in the workpiece frame with a
//! programmed feed, and the bounds on what a tool path may ask of the planner.

use crate::kinematics::{Joints, Pose};
use crate::profile::FieldError;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Largest number of IPO samples a job may plan or give: 500 000 samples are 50 minutes of
/// motion at `Ts` = 6 ms (the paper's part lasts 52 s). The search, the calibration and the
/// stored artefacts all grow with it.
pub const MAX_SAMPLES: usize = 500_000;
/// Largest coordinate of a tool-tip position or a linear machine axis, mm (100 m, far beyond any
/// machine's travel: it only keeps the planner's fine grid finite).
pub const MAX_COORDINATE_MM: f64 = 100_000.0;
/// Programmed feeds accepted, mm/min.
pub const FEED_RANGE_MM_MIN: [f64; 2] = [1.0, 1_000_000.0];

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
    /// Rest after the block's last pose, s (a program's `DELAY/`, `G4` or `STOP`): the machine
    /// stands still for `⌈dwell_s / Ts⌉` samples, which do not cut.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub dwell_s: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Longest dwell of one block, s.
pub const MAX_DWELL_S: f64 = 3600.0;

impl ToolpathBlock {
    /// A block of CL poses only.
    pub fn new(cutting: bool, feed_mm_min: f64, poses: Vec<[f64; 6]>) -> Self {
        ToolpathBlock {
            cutting,
            feed_mm_min,
            poses,
            joints: None,
            dwell_s: 0.0,
        }
    }

    /// Pose `i` with its machine axes, when given.
    pub(super) fn point(&self, i: usize) -> (&[f64; 6], Option<&Joints>) {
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
            let [lo, hi] = FEED_RANGE_MM_MIN;
            if !(lo..=hi).contains(&block.feed_mm_min) {
                return Err(FieldError::new(
                    at("feed_mm_min"),
                    format!(
                        "must be a feed in {lo} … {hi} mm/min, got {:?}",
                        block.feed_mm_min
                    ),
                ));
            }
            if !(0.0..=MAX_DWELL_S).contains(&block.dwell_s) {
                return Err(FieldError::new(
                    at("dwell_s"),
                    format!(
                        "must be a dwell in 0 … {MAX_DWELL_S} s, got {:?}",
                        block.dwell_s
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
                    if let Some(v) = q.iter().find(|v| v.abs() > MAX_COORDINATE_MM) {
                        return Err(FieldError::new(
                            at(&format!("joints[{i}]")),
                            format!("{v} lies beyond ±{MAX_COORDINATE_MM}"),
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
                if let Some(v) = p[..3].iter().find(|v| v.abs() > MAX_COORDINATE_MM) {
                    return Err(FieldError::new(
                        at(&format!("poses[{i}]")),
                        format!("the coordinate {v} mm lies beyond ±{MAX_COORDINATE_MM} mm"),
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

impl Toolpath {
    /// A lower bound of the motion's duration, s: every chord of the tool tip (from the previous
    /// block's last pose on) at its block's programmed feed. The planner is never faster.
    pub fn min_duration_s(&self) -> f64 {
        let mut last: Option<Vector3<f64>> = None;
        let mut duration = 0.0;
        for block in &self.blocks {
            let feed_mm_s = block.feed_mm_min / 60.0;
            for p in &block.poses {
                let cl = Vector3::new(p[0], p[1], p[2]);
                if let Some(l) = last {
                    duration += (cl - l).norm() / feed_mm_s;
                }
                last = Some(cl);
            }
            duration += block.dwell_s;
        }
        duration
    }

    /// Checks [`Toolpath::validate`] and that the motion fits [`MAX_SAMPLES`] samples of `ts` s
    /// at the programmed feeds.
    pub fn validate_for(&self, ts: f64) -> Result<(), FieldError> {
        self.validate()?;
        let duration = self.min_duration_s();
        let limit = MAX_SAMPLES as f64 * ts;
        if duration.is_nan() || duration > limit {
            return Err(FieldError::new(
                "blocks",
                format!(
                    "the motion lasts at least {duration:.0} s at the programmed feeds; a job plans \
                     at most {MAX_SAMPLES} samples ({limit:.0} s)"
                ),
            ));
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

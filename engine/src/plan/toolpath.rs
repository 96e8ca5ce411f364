//! The CL tool path a job gives (docs/model.md §10): blocks of poses in the workpiece frame with a
//! programmed feed, and the bounds on what a tool path may ask of the planner.

use crate::axis::MAX_COORDINATE_MM;
use crate::error::FieldError;
use crate::kinematics::{Joints, Pose};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Largest number of IPO samples a job may plan or give: 500 000 samples are 50 minutes of
/// motion at `Ts` = 6 ms (the paper's part lasts 52 s). The search, the calibration and the
/// stored artefacts all grow with it.
pub const MAX_SAMPLES: usize = 500_000;
/// Programmed feeds accepted, mm/min.
pub const FEED_RANGE_MM_MIN: [f64; 2] = [1.0, 1_000_000.0];

/// A CL tool path as a CAM post-processor writes it, in the workpiece frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Toolpath {
    /// Blocks, each planned rest to rest; a block starts where the previous one ended.
    pub blocks: Vec<ToolpathBlock>,
    /// How far the planned path may lie from the programmed points (a CNC's look-ahead fits
    /// them within it, docs/model.md §10 "Programs as posts write them"); absent, the path goes exactly
    /// through every point (a spline through them), as for a path computed to full precision.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<PathTolerance>,
}

/// The tolerance a CNC's look-ahead smooths a program within (LinuxCNC `G64 P`, Sinumerik
/// `CYCLE832`, Heidenhain cycle 32, an APT program's `INTOL`/`OUTTOL`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathTolerance {
    /// Largest distance of the planned tool tip from a programmed point, mm.
    pub position_mm: f64,
    /// Largest angle of the planned tool axis from a programmed one, degrees.
    pub orientation_deg: f64,
}

impl PathTolerance {
    /// The tolerance of a program that states none (`trajectory.program.path_tolerance_mm`):
    /// 0.01 mm, the finishing setting of the CNCs' smoothing cycles (`CYCLE832(0.01)`, cycle 32
    /// `T0.01`) and ten times the rounding of a post that writes 3 decimals; 0.1°, above the
    /// rounding of a unit tool axis written with 3 decimals (5e-4 per component, up to 0.05°).
    /// Chosen by the rounding benchmark (`bench/rounding.sh`): at 5 µm a 3-decimal APT `wave`
    /// plans 1.2 % more samples than the exact one and its REF lies 4.2 % lower; at 10 µm,
    /// 0.8 % and 1.5 %.
    pub const DEFAULT: PathTolerance = PathTolerance {
        position_mm: 0.01,
        orientation_deg: 0.1,
    };
    /// Accepted range of [`PathTolerance::position_mm`], mm.
    pub const POSITION_RANGE_MM: [f64; 2] = [1e-4, 1.0];
    /// Accepted range of [`PathTolerance::orientation_deg`], degrees.
    pub const ORIENTATION_RANGE_DEG: [f64; 2] = [1e-4, 5.0];

    /// The orientation tolerance, rad.
    pub fn orientation_rad(&self) -> f64 {
        self.orientation_deg.to_radians()
    }

    /// Checks both values against their ranges; errors name `position_mm` or `orientation_deg`.
    pub fn validate(&self) -> Result<(), FieldError> {
        let check = |field: &str, v: f64, [lo, hi]: [f64; 2], unit: &str| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(FieldError::new(
                    field,
                    format!("must lie in {lo} … {hi} {unit}, got {v:?}"),
                ))
            }
        };
        check(
            "position_mm",
            self.position_mm,
            Self::POSITION_RANGE_MM,
            "mm",
        )?;
        check(
            "orientation_deg",
            self.orientation_deg,
            Self::ORIENTATION_RANGE_DEG,
            "degrees",
        )
    }
}

/// Why the machine comes to rest after a block (the planner plans each block rest to rest).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopCause {
    /// The block ends as a tool path's blocks do: each one is planned rest to rest.
    BlockEnd,
    /// A change between rapid and feed motion (`G0` ↔ `G1`, `RAPID`).
    MotionKind,
    /// A dwell (`G4`, `DELAY/`).
    Dwell,
    /// A program stop (`M0`, `STOP`).
    ProgramStop,
    /// An optional stop (`M1`, `OPSTOP`).
    OptionalStop,
    /// Exact stop (`G61` modal, `G9` on the block).
    ExactStop,
    /// The end of a machining section (APT `END`).
    End,
    /// A corner the path cannot blend within its tolerance: the planner stops there.
    Corner,
    /// The end of the program.
    ProgramEnd,
}

impl StopCause {
    pub fn name(self) -> &'static str {
        match self {
            StopCause::BlockEnd => "block_end",
            StopCause::MotionKind => "motion_kind",
            StopCause::Dwell => "dwell",
            StopCause::ProgramStop => "program_stop",
            StopCause::OptionalStop => "optional_stop",
            StopCause::ExactStop => "exact_stop",
            StopCause::End => "end",
            StopCause::Corner => "corner",
            StopCause::ProgramEnd => "program_end",
        }
    }
}

/// One block of a tool path: consecutive poses the machine runs without stopping, at one
/// programmed feed or at a feed per move.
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
    /// The programmed feed of the move that ends at each pose, mm/min (the first: the move from
    /// where the previous block ended), when the moves of the block differ in feed (a program's
    /// `F` words, `G93` inverse-time moves): the planner blends through them without stopping.
    /// Absent, every move runs at `feed_mm_min`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feeds_mm_min: Option<Vec<f64>>,
    /// The program line of each pose (from 1), when the path was read from a program: the
    /// report names moves and stops by it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lines: Option<Vec<u32>>,
    /// Why the machine rests after this block; absent: [`StopCause::BlockEnd`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<StopCause>,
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
            feeds_mm_min: None,
            lines: None,
            stop: None,
        }
    }

    /// The programmed feed of the move that ends at pose `i`, mm/min.
    pub fn feed_into(&self, i: usize) -> f64 {
        self.feeds_mm_min
            .as_ref()
            .map_or(self.feed_mm_min, |f| f[i])
    }

    /// Pose `i` with its machine axes, when given.
    pub(super) fn point(&self, i: usize) -> (&[f64; 6], Option<&Joints>) {
        (&self.poses[i], self.joints.as_ref().map(|j| &j[i]))
    }
}

impl Toolpath {
    /// A tool path through its points exactly (no [`Toolpath::tolerance`]).
    pub fn new(blocks: Vec<ToolpathBlock>) -> Self {
        Toolpath {
            blocks,
            tolerance: None,
        }
    }

    /// Checks the shape of the path; errors name the block and pose.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.blocks.is_empty() {
            return Err(FieldError::new("blocks", "the tool path has no block"));
        }
        if let Some(t) = &self.tolerance {
            t.validate().map_err(|e| e.within("tolerance"))?;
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
            let per_pose = |field: &str, len: usize| {
                if len == block.poses.len() {
                    Ok(())
                } else {
                    Err(FieldError::new(
                        at(field),
                        format!("has {len} entries for {} poses", block.poses.len()),
                    ))
                }
            };
            if let Some(feeds) = &block.feeds_mm_min {
                per_pose("feeds_mm_min", feeds.len())?;
                if let Some((i, f)) = feeds
                    .iter()
                    .enumerate()
                    .find(|(_, f)| !(lo..=hi).contains(*f))
                {
                    return Err(FieldError::new(
                        at(&format!("feeds_mm_min[{i}]")),
                        format!("must be a feed in {lo} … {hi} mm/min, got {f:?}"),
                    ));
                }
            }
            if let Some(lines) = &block.lines {
                per_pose("lines", lines.len())?;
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
    fn min_duration_s(&self) -> f64 {
        let mut last: Option<Vector3<f64>> = None;
        let mut duration = 0.0;
        for block in &self.blocks {
            for (i, p) in block.poses.iter().enumerate() {
                let cl = Vector3::new(p[0], p[1], p[2]);
                if let Some(l) = last {
                    duration += (cl - l).norm() / (block.feed_into(i) / 60.0);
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

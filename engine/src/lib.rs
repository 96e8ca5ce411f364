//! # OGA engine
//!
//! Pure, deterministic numerics of the Off-line Gain Adjustment (Duong et al., 2018). No I/O, no
//! async, no SQL: every function takes its inputs and returns its outputs, so that a worker, a
//! test or a benchmark can drive it and the same inputs always give bit-identical results.
//!
//! ## Layout
//! - [`activity`]: how much a schedule's gains move (reversals per second, total variation).
//! - [`axis`]: the five machine axes and per-axis containers.
//! - [`calibrate`]: the best fixed gains `K*` on the paper's grid (docs/model.md §9).
//! - [`search`]: the receding-horizon search, its evaluators, segments and verification.
//! - [`robustness`]: a schedule replayed on perturbed models (inertia, friction, current lag).
//! - [`heldout`]: a schedule replayed on held-out models of another structure, among them a
//!   second, independent simulator of the drive.
//! - [`profile`]: the machine profile (every per-axis parameter of docs/model.md §3) and its validation.
//! - [`drive`]: the cascaded feed-drive simulator of one axis (docs/model.md §3).
//! - [`identify`]: fits an axis's drive parameters to a recorded servo trace (docs/model.md §3).
//! - [`stability`]: gain and phase margins of the linearised position loop (docs/model.md §4, Eq. 17).
//! - [`kinematics`]: FKT and IKT of the table-table A/C machine (docs/model.md §5).
//! - [`tool`]: tool geometry and the contact point (Eqs. 5–6).
//! - [`contour`]: contour errors against the reference contact path (Eqs. 1–4, 13).
//! - [`plan`]: the feedrate planner, CL tool path → setpoints at `Ts` (docs/model.md §10).
//! - [`program`]: APT/CL and G-code readers and writers (a CAM program ↔ a CL tool path).
//! - [`wave`]: the `wave` benchmark tool path (docs/model.md §11).
//! - [`cone`]: the five-axis `cone` benchmark tool path after NAS 979 (docs/model.md §11).
//! - [`trajectory`]: a planned trajectory with its reference path, and constant-gain simulation.

pub mod activity;
pub mod axis;
pub mod calibrate;
pub mod cone;
pub mod contour;
pub mod kinematics;
pub mod plan;
pub mod program;
pub mod tool;
pub mod trajectory;
pub mod wave;

pub mod drive;
pub mod error;
pub mod heldout;
pub mod identify;

pub mod profile;
pub mod robustness;
pub mod search;
pub mod stability;

pub use nalgebra::Vector3;

/// Conversion of a position-loop gain `KP` as CNCs display it, in (m/min)/mm or
/// (rad/min)/mrad, to the loop gain `Kv` in 1/s (docs/model.md §2): `Kv = KP · 1000/60`.
pub fn kv_from_kp(kp: f64) -> f64 {
    kp * 1000.0 / 60.0
}

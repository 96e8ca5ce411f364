//! The five-axis benchmark `cone` (docs/model.md §11), after NAS 979 / ISO 10791-7: a cone frustum
//! finished by constant-height contours, generated as a CL tool path as a CAM system sends it.
//!
//! **Geometry.** In the cone's own frame K (axis `+z_K`, base in `z_K = 0`) the surface point at
//! height `h` and angle `θ` is `P = (ρ(h) cos θ, ρ(h) sin θ, h)` with `ρ(h) = R₀ − h·tan α`
//! (`R₀` = 40 mm, half apex angle `α` = 15°). Its outward unit normal is
//! `n = (cos α cos θ, cos α sin θ, sin α)` and the feed direction of a counter-clockwise contour
//! `f = (−sin θ, cos θ, 0)`. The cone stands on a wedge: K maps into the workpiece frame W by
//! `p_W = Rx(β)·p_K + (0, 0, z₀)`, with the inclination `β` = 10° and the base centre `z₀` =
//! 10 mm above the table face, on the C axis (so the whole base lies above the table).
//!
//! **Tool.** Ball end `r` = 5 mm, tool axis along the normal with a lead `λ` = 5° in the feed
//! direction, `u = cos λ·n + sin λ·f`, and `C_L = C_C + r(n − u)` (Eq. 5 with `R = 0`), so the
//! contact point the engine recovers from a pose (Eqs. 5–6) is the surface point.
//!
//! **Contours and links.** Contour `i` (`i = 0 … N−1`) lies at `h_i = h₀ + i·Δh` (`h₀` = 5 mm,
//! `Δh` = 1 mm), starts and ends at `θ₀` = 90° and makes one full counter-clockwise turn; a
//! rapid, non-cutting link goes straight up the cone to the next contour at `θ₀ − 2°` and along
//! it to its start (a tangential lead-in, [`LEAD_IN_RAD`]).
//!
//! **Machine axes.** `A = ±acos(u_z)`: the first pose, from the machine's home `(A, C) = (0, 0)`,
//! takes the branch `A > 0` (A ≈ 65°, C ≈ −5.5°), and every later pose the branch continuous with
//! the one before (docs/model.md §5). `u_z(θ) = sin β (cos λ cos α sin θ + sin λ cos θ) + cos β cos λ sin α`,
//! so A sweeps `acos(u_z)` over `[A_min, A_max]` ≈ 65.1° … 85.0° once per turn ([`a_range`]).
//! The azimuth of `u` grows by 360° per turn, so C falls by exactly 360° per contour; C is an
//! endless rotary table and is **not unwound**: the links keep C, and after contour `i` it stands
//! 360°·(i+1) below its start. X, Y and Z follow from the point map and move all the time.

use crate::plan::{Toolpath, ToolpathBlock};
use crate::tool::Tool;
use nalgebra::{Rotation3, Vector3};
use std::f64::consts::PI;

/// Parameters of the benchmark; [`ConeOptions::default`] gives docs/model.md §11.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeOptions {
    /// Number of finishing contours.
    pub contours: usize,
    /// Radius of the cone at its base, mm (NAS 979: Ø 80 mm).
    pub base_radius_mm: f64,
    /// Half apex angle `α`, degrees.
    pub half_apex_deg: f64,
    /// Inclination `β` of the cone axis on the table (about the table's X), degrees.
    pub inclination_deg: f64,
    /// Height `z₀` of the base centre above the table face, mm.
    pub base_height_mm: f64,
    /// Height `h₀` of the first contour above the base, along the cone axis, mm.
    pub first_height_mm: f64,
    /// Step `Δh` between contours along the cone axis, mm.
    pub step_mm: f64,
    /// Ball-end tool radius `r`, mm.
    pub tool_radius_mm: f64,
    /// Lead `λ` of the tool axis in the feed direction, degrees.
    pub lead_deg: f64,
    /// Programmed feed, mm/min.
    pub feed_mm_min: f64,
    /// Feed of the links, mm/min: the machine's rapid traverse.
    pub link_feed_mm_min: f64,
    /// CAM chordal tolerance on the contact path, mm.
    pub tolerance_mm: f64,
}

impl Default for ConeOptions {
    fn default() -> Self {
        ConeOptions {
            contours: 1,
            base_radius_mm: 40.0,
            half_apex_deg: 15.0,
            inclination_deg: 10.0,
            base_height_mm: 10.0,
            first_height_mm: 5.0,
            step_mm: 1.0,
            tool_radius_mm: 5.0,
            lead_deg: 5.0,
            feed_mm_min: 3000.0,
            link_feed_mm_min: crate::profile::MachineProfile::mikron_ucp710().rapid_feed_mm_min(),
            tolerance_mm: 1e-4,
        }
    }
}

/// Angle `θ₀` where every contour starts and ends, rad.
pub const START_ANGLE: f64 = PI / 2.0;

/// Arc of the tangential lead-in before each later contour, rad (2°).
///
/// The tool rests where a contour starts, and at rest Eq. 6 takes the feed direction of the
/// nearest motion before: with a link straight up the cone, the reference contact points of a
/// contour's first samples (11 samples, before the tip moves 10 µm per sample) would lie 20.8 µm
/// off the cone (measured). A lead-in along the contour itself, at the contour's pose spacing,
/// makes that motion tangent to the contour, as a CAM system's lead-in does.
pub const LEAD_IN_RAD: f64 = 2.0 * PI / 180.0;

impl ConeOptions {
    /// Height `h_i` of contour `i` along the cone axis, mm.
    pub fn height(&self, contour: usize) -> f64 {
        self.first_height_mm + self.step_mm * contour as f64
    }

    /// Cone radius `ρ(h) = R₀ − h·tan α` at height `h` along its axis, mm.
    pub fn radius(&self, h: f64) -> f64 {
        self.base_radius_mm - h * self.half_apex_deg.to_radians().tan()
    }

    /// The map of the cone's frame K into the workpiece frame W: `Rx(β)` and the base centre.
    pub fn placement(&self) -> (Rotation3<f64>, Vector3<f64>) {
        (
            Rotation3::from_axis_angle(&Vector3::x_axis(), self.inclination_deg.to_radians()),
            Vector3::new(0.0, 0.0, self.base_height_mm),
        )
    }

    /// Contact point, unit outward normal and unit feed direction at `(h, θ)`, in W.
    pub fn surface_frame(&self, h: f64, theta: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (sin_t, cos_t) = theta.sin_cos();
        let (sin_a, cos_a) = self.half_apex_deg.to_radians().sin_cos();
        let rho = self.radius(h);
        let (rot, base) = self.placement();
        (
            rot * Vector3::new(rho * cos_t, rho * sin_t, h) + base,
            rot * Vector3::new(cos_a * cos_t, cos_a * sin_t, sin_a),
            rot * Vector3::new(-sin_t, cos_t, 0.0),
        )
    }

    /// Poses per contour that keep the chordal error of the contact circle below the tolerance
    /// (a chord of length `L` on a radius `ρ` deviates by `L²/(8ρ)`; 5 % margin).
    fn steps_per_contour(&self, h: f64) -> usize {
        let rho = self.radius(h);
        let chord = (8.0 * 0.95 * self.tolerance_mm * rho).sqrt();
        (2.0 * PI * rho / chord).ceil() as usize
    }

    /// Closed form of the tool axis's `u_z` over a turn: `[min, max]`, so that A sweeps
    /// `[acos(max), acos(min)]`.
    fn tool_axis_z_range(&self) -> [f64; 2] {
        let (sin_a, cos_a) = self.half_apex_deg.to_radians().sin_cos();
        let (sin_b, cos_b) = self.inclination_deg.to_radians().sin_cos();
        let (sin_l, cos_l) = self.lead_deg.to_radians().sin_cos();
        let mean = cos_b * cos_l * sin_a;
        let swing = sin_b * (cos_l * cos_l * cos_a * cos_a + sin_l * sin_l).sqrt();
        [mean - swing, mean + swing]
    }
}

/// The A range over a turn, rad: `[acos(max u_z), acos(min u_z)]`.
pub fn a_range(options: &ConeOptions) -> [f64; 2] {
    let [lo, hi] = options.tool_axis_z_range();
    [hi.acos(), lo.acos()]
}

/// The tool used by the benchmark.
pub fn tool(options: &ConeOptions) -> Tool {
    Tool::ball(options.tool_radius_mm)
}

/// The CL pose `[x, y, z, i, j, k]` touching the cone at `(h, θ)`.
pub fn pose(options: &ConeOptions, h: f64, theta: f64) -> [f64; 6] {
    let (cc, n, f) = options.surface_frame(h, theta);
    let (sin_l, cos_l) = options.lead_deg.to_radians().sin_cos();
    let u = cos_l * n + sin_l * f;
    let cl = cc + options.tool_radius_mm * (n - u);
    [cl.x, cl.y, cl.z, u.x, u.y, u.z]
}

/// The CL tool path: `contours` cutting blocks joined by non-cutting links.
pub fn toolpath(options: &ConeOptions) -> Toolpath {
    let mut blocks: Vec<ToolpathBlock> = Vec::new();
    for i in 0..options.contours {
        let h = options.height(i);
        let steps = options.steps_per_contour(h);
        let poses: Vec<[f64; 6]> = (0..=steps)
            .map(|s| {
                // The last pose closes the turn exactly where the first one lies.
                let s = if s == steps { 0 } else { s };
                pose(options, h, START_ANGLE + 2.0 * PI * s as f64 / steps as f64)
            })
            .collect();
        if let Some(previous) = blocks.last() {
            // Up the cone to the lead-in, then along the next contour to its start.
            let from = *previous.poses.last().expect("contour has poses");
            let lead_in = (steps as f64 * LEAD_IN_RAD / (2.0 * PI)).ceil() as usize;
            let mut link = vec![from];
            link.extend((0..=lead_in).map(|s| {
                let before = (lead_in - s) as f64;
                pose(options, h, START_ANGLE - 2.0 * PI * before / steps as f64)
            }));
            blocks.push(ToolpathBlock::new(false, options.link_feed_mm_min, link));
        }
        blocks.push(ToolpathBlock::new(true, options.feed_mm_min, poses));
    }
    Toolpath::new(blocks)
}

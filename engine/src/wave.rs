//! The `wave` benchmark (docs/model.md §11), generated as a CL tool path exactly as a CAM system would
//! send it, so that it goes through the planner like any user's path.
//!
//! Surface `z = h(y) = 6·sin(2πy/100) + 1.2·sin(2πy/40 + 0.7)` mm, `y ∈ [0, 100]`, independent of
//! x. Parallel-plane (YZ) zig-zag finishing passes at `x = 0, 2, 4, …` mm; ball-end tool, tilt
//! towards the feed direction, zero yaw. Between passes a rapid (non-cutting) link moves X by the
//! step-over; because the tilt follows the feed direction, the link also turns the tool axis to
//! the next pass's orientation.

use crate::plan::{Toolpath, ToolpathBlock};
use crate::tool::Tool;
use nalgebra::Vector3;
use std::f64::consts::PI;

/// Parameters of the benchmark; [`WaveOptions::default`] gives docs/model.md §11.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaveOptions {
    /// Number of finishing passes.
    pub passes: usize,
    /// Distance between passes along X, mm.
    pub stepover_mm: f64,
    /// Ball-end tool radius `r`, mm.
    pub tool_radius_mm: f64,
    /// Tilt of the tool axis towards the feed direction, degrees.
    pub tilt_deg: f64,
    /// Programmed feed, mm/min.
    pub feed_mm_min: f64,
    /// Feed of the links between passes, mm/min: the machine's rapid traverse, so that the
    /// links are rapid moves (`RAPID`, `G0`) in every program format.
    pub link_feed_mm_min: f64,
    /// CAM chordal tolerance on the contact path, mm.
    pub tolerance_mm: f64,
}

impl Default for WaveOptions {
    fn default() -> Self {
        WaveOptions {
            passes: 1,
            stepover_mm: 2.0,
            tool_radius_mm: 5.0,
            tilt_deg: 5.0,
            feed_mm_min: 3000.0,
            link_feed_mm_min: crate::profile::MachineProfile::mikron_ucp710().rapid_feed_mm_min(),
            tolerance_mm: 1e-4,
        }
    }
}

/// Length of the profile along Y, mm.
pub const SPAN_MM: f64 = 100.0;

/// `h(y)` and its first two derivatives.
pub fn height(y: f64) -> (f64, f64, f64) {
    let (w1, w2) = (2.0 * PI / 100.0, 2.0 * PI / 40.0);
    let (p1, p2) = (w1 * y, w2 * y + 0.7);
    (
        6.0 * p1.sin() + 1.2 * p2.sin(),
        6.0 * w1 * p1.cos() + 1.2 * w2 * p2.cos(),
        -6.0 * w1 * w1 * p1.sin() - 1.2 * w2 * w2 * p2.sin(),
    )
}

/// Curvature radius of the profile at `y`, mm.
pub fn curvature_radius(y: f64) -> f64 {
    let (_, d1, d2) = height(y);
    (1.0 + d1 * d1).powf(1.5) / d2.abs()
}

/// Number of equal Y steps over the span that keeps the chordal error below `tolerance_mm`
/// (a chord of length `L` on a radius `ρ` deviates by `L²/(8ρ)`).
pub fn steps_for_tolerance(tolerance_mm: f64) -> usize {
    let dense = 20_000;
    let mut dy_min = f64::INFINITY;
    for i in 0..=dense {
        let y = SPAN_MM * i as f64 / dense as f64;
        let (_, d1, _) = height(y);
        // 5 % margin: the sag formula is exact only on a circle.
        let chord = (8.0 * 0.95 * tolerance_mm * curvature_radius(y)).sqrt();
        dy_min = dy_min.min(chord / (1.0 + d1 * d1).sqrt());
    }
    (SPAN_MM / dy_min).ceil() as usize
}

/// Contact point, unit surface normal and unit forward (increasing y) feed direction at `(x, y)`.
pub fn surface_frame(x: f64, y: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let (h, d1, _) = height(y);
    let norm = (1.0 + d1 * d1).sqrt();
    (
        Vector3::new(x, y, h),
        Vector3::new(0.0, -d1, 1.0) / norm,
        Vector3::new(0.0, 1.0, d1) / norm,
    )
}

/// The tool used by the benchmark.
pub fn tool(options: &WaveOptions) -> Tool {
    Tool::ball(options.tool_radius_mm)
}

/// The CL tool path: `passes` cutting blocks joined by non-cutting links.
pub fn toolpath(options: &WaveOptions) -> Toolpath {
    let steps = steps_for_tolerance(options.tolerance_mm);
    let r = options.tool_radius_mm;
    let (sin_t, cos_t) = options.tilt_deg.to_radians().sin_cos();
    let mut blocks: Vec<ToolpathBlock> = Vec::new();
    for pass in 0..options.passes {
        let x = options.stepover_mm * pass as f64;
        let forward = pass % 2 == 0;
        let poses: Vec<[f64; 6]> = (0..=steps)
            .map(|i| {
                let i = if forward { i } else { steps - i };
                let y = SPAN_MM * i as f64 / steps as f64;
                let (cc, n, f) = surface_frame(x, y);
                let f = if forward { f } else { -f };
                let u = cos_t * n + sin_t * f;
                let cl = cc + r * (n - u);
                [cl.x, cl.y, cl.z, u.x, u.y, u.z]
            })
            .collect();
        if let Some(previous) = blocks.last() {
            let from = *previous.poses.last().expect("pass has poses");
            blocks.push(ToolpathBlock::new(
                false,
                options.link_feed_mm_min,
                vec![from, poses[0]],
            ));
        }
        blocks.push(ToolpathBlock::new(true, options.feed_mm_min, poses));
    }
    Toolpath::new(blocks)
}

//! Circular and helical arcs (`CIRCLE/` + `GOTO`, `G2`/`G3`) as chords within a tolerance.
//!
//! An arc runs from its start `p0` to its end `p1` around the line through the centre `c` along
//! the unit axis `n`, counter-clockwise about `n` (right-hand rule) unless clockwise is asked.
//! The components along `n` are interpolated linearly (a helix), and so is the radius between
//! the start and the end radius (they differ only by the program's rounding). A chord of angle
//! `φ` on a circle of radius `r` deviates from the arc by the sagitta `r·(1 − cos(φ/2))`, so
//! chords of at most `φ_max = 2·acos(1 − tol/r)` keep the chordal error within `tol`.

use nalgebra::Vector3;

/// Chordal error of linearised arcs when the program gives no tolerance, mm.
pub const DEFAULT_TOLERANCE_MM: f64 = 1e-4;
/// Smallest tolerance used, mm: a program's tighter one is raised to it.
pub const MIN_TOLERANCE_MM: f64 = 1e-6;
/// Start and end radius may differ by this much, mm, or by [`RADIUS_MISMATCH_RELATIVE`] of the
/// radius, before an arc is refused (LinuxCNC's rule).
pub const RADIUS_MISMATCH_MM: f64 = 0.002;
pub const RADIUS_MISMATCH_RELATIVE: f64 = 0.001;
/// Most chords one arc may become (a 1 m radius at 1e-6 mm is still far below).
pub const MAX_CHORDS: usize = 1_000_000;

/// An arc as a program gives it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arc {
    pub start: Vector3<f64>,
    pub end: Vector3<f64>,
    pub centre: Vector3<f64>,
    /// Unit axis of the arc.
    pub axis: Vector3<f64>,
    /// Clockwise about `axis` (`G2`); counter-clockwise (`G3`, `CIRCLE/`) otherwise.
    pub clockwise: bool,
}

/// Why an arc cannot be linearised.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ArcError {
    #[error("the arc's start lies on its axis (radius 0)")]
    ZeroRadius,
    #[error("start radius {start:.6} mm and end radius {end:.6} mm differ")]
    RadiusMismatch { start: f64, end: f64 },
    #[error("the arc needs more than {MAX_CHORDS} chords at a tolerance of {tolerance} mm")]
    TooManyChords { tolerance: f64 },
}

impl Arc {
    /// Radius at the start, mm.
    pub fn radius(&self) -> f64 {
        radial(self.start - self.centre, &self.axis).norm()
    }

    /// Signed sweep angle, rad: in `(0, 2π]` counter-clockwise, `[−2π, 0)` clockwise; an arc
    /// whose end lies at its start (in the plane) is a full turn.
    pub fn sweep(&self) -> f64 {
        let n = self.axis;
        let v0 = radial(self.start - self.centre, &n);
        let v1 = radial(self.end - self.centre, &n);
        let mut ccw = v0.cross(&v1).dot(&n).atan2(v0.dot(&v1));
        if ccw < 0.0 {
            ccw += std::f64::consts::TAU;
        }
        // An end within 1e-9 rad of the start closes the circle.
        let full = !(1e-9..=std::f64::consts::TAU - 1e-9).contains(&ccw);
        let turn = std::f64::consts::TAU;
        match (full, self.clockwise) {
            (true, false) => turn,
            (true, true) => -turn,
            (false, false) => ccw,
            (false, true) => ccw - turn,
        }
    }

    /// The points of the chords after the start, the last one the end exactly; every chord
    /// deviates from the arc by at most `tolerance_mm` in the arc's plane.
    pub fn chords(&self, tolerance_mm: f64) -> Result<Vec<Vector3<f64>>, ArcError> {
        let n = self.axis;
        let (d0, d1) = (self.start - self.centre, self.end - self.centre);
        let (v0, v1) = (radial(d0, &n), radial(d1, &n));
        let (r0, r1) = (v0.norm(), v1.norm());
        if r0 < 1e-9 {
            return Err(ArcError::ZeroRadius);
        }
        let mismatch = (r1 - r0).abs();
        if mismatch > RADIUS_MISMATCH_MM && mismatch > RADIUS_MISMATCH_RELATIVE * r0 {
            return Err(ArcError::RadiusMismatch { start: r0, end: r1 });
        }
        let sweep = self.sweep();
        let r = r0.max(r1);
        let phi_max = if tolerance_mm >= r {
            std::f64::consts::PI
        } else {
            2.0 * (1.0 - tolerance_mm / r).acos()
        };
        let count = (sweep.abs() / phi_max).ceil();
        if count.is_nan() || count > MAX_CHORDS as f64 {
            return Err(ArcError::TooManyChords {
                tolerance: tolerance_mm,
            });
        }
        let count = (count as usize).max(1);
        let (h0, h1) = (d0.dot(&n), d1.dot(&n));
        let u0 = v0 / r0;
        let w0 = n.cross(&u0);
        let mut out = Vec::with_capacity(count);
        for i in 1..count {
            let f = i as f64 / count as f64;
            let (sin, cos) = (sweep * f).sin_cos();
            let radius = r0 + (r1 - r0) * f;
            out.push(self.centre + n * (h0 + (h1 - h0) * f) + (u0 * cos + w0 * sin) * radius);
        }
        out.push(self.end);
        Ok(out)
    }
}

/// The part of `d` perpendicular to the unit vector `n`.
fn radial(d: Vector3<f64>, n: &Vector3<f64>) -> Vector3<f64> {
    d - n * d.dot(n)
}

//! Tool geometry and the tool contact point (Eqs. 5–6).

use crate::error::FieldError;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A toric tool: torus radius `R` and tube radius `r`, mm. Ball end: `R = 0`, `r` = radius;
/// flat end: `r = 0`, `R` = radius.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tool {
    /// Torus (large) radius `R`, mm.
    pub torus_radius_mm: f64,
    /// Tube (small, corner) radius `r`, mm.
    pub tube_radius_mm: f64,
}

impl Tool {
    /// A ball-end tool of the given radius, mm.
    pub fn ball(radius_mm: f64) -> Self {
        Tool {
            torus_radius_mm: 0.0,
            tube_radius_mm: radius_mm,
        }
    }

    pub fn validate(&self) -> Result<(), FieldError> {
        for (field, v) in [
            ("torus_radius_mm", self.torus_radius_mm),
            ("tube_radius_mm", self.tube_radius_mm),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(FieldError::new(
                    field,
                    format!("must be a finite length ≥ 0, got {v}"),
                ));
            }
        }
        if self.torus_radius_mm + self.tube_radius_mm <= 0.0 {
            return Err(FieldError::new(
                "tube_radius_mm",
                "the tool needs a non-zero radius",
            ));
        }
        Ok(())
    }

    /// Surface normal at the contact point for zero yaw and non-zero tilt:
    /// `n = ((f × u)/‖f × u‖) × f`, with `f` the unit feed direction and `u` the tool axis;
    /// `None` for a move along the tool axis (a plunge or a retract, `‖f × u‖` below
    /// [`MIN_TILT_SIN`]), where Eq. 5 defines no contact point.
    #[inline]
    pub fn normal(f: &Vector3<f64>, u: &Vector3<f64>) -> Option<Vector3<f64>> {
        let c = f.cross(u);
        let length = c.norm();
        (length >= MIN_TILT_SIN).then(|| c.unscale(length).cross(f))
    }

    /// Contact point (Eq. 5): `C_C = C_L − r(n − u) − R·((u × n)/‖u × n‖) × u`.
    #[inline]
    pub fn contact_point(
        &self,
        cl: &Vector3<f64>,
        u: &Vector3<f64>,
        n: &Vector3<f64>,
    ) -> Vector3<f64> {
        let mut cc = cl - self.tube_radius_mm * (n - u);
        if self.torus_radius_mm != 0.0 {
            cc -= self.torus_radius_mm * u.cross(n).normalize().cross(u);
        }
        cc
    }
}

/// The smallest angle between the feed direction and the tool axis (or its opposite) for which
/// the contact point is taken from Eq. 5, degrees: closer to the axis the move plunges or
/// retracts, the normal `(f × u) × f` turns with round-off, and the normal of the nearest
/// sample that cuts sideways stands in. The planner does not count such samples as cutting.
pub const MIN_TILT_DEG: f64 = 10.0;
/// `sin(MIN_TILT_DEG)`.
pub const MIN_TILT_SIN: f64 = 0.173_648_177_666_930_35;

/// Shortest chord, mm, over which a feed direction is taken from tool-tip motion. Starting from
/// rest, friction makes the axes break away one after the other, so over a few micrometres the
/// tool tip does not move along the path and its direction says nothing about the surface.
pub const MIN_FEED_CHORD_MM: f64 = 0.01;

/// Unit feed direction from the tool-tip points before and after a sample (Eq. 6, central
/// difference in arc length); `None` when they are closer than [`MIN_FEED_CHORD_MM`].
#[inline]
pub fn feed_direction(before: &Vector3<f64>, after: &Vector3<f64>) -> Option<Vector3<f64>> {
    let chord = after - before;
    let length = chord.norm();
    (length >= MIN_FEED_CHORD_MM).then(|| chord / length)
}

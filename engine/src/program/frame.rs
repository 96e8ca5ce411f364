//! Coordinate frames a program may put its poses in (`MCS/`, `MSYS/`, `TRACUT/`): a rigid
//! transform `p_w = R·p + t` from the program's frame into the workpiece frame of docs/model.md §5.
//! Tool axes turn with `R` only. A matrix as written is rounded to the program's decimals, so a
//! rotation within [`ORTHONORMAL_TOLERANCE`] of orthonormal is replaced by its nearest rotation
//! (the polar factor `U·Vᵀ` of its SVD); one further off — a scaling or a shear — is refused.

use nalgebra::{Matrix3, Vector3};

/// Largest entry of `RᵀR − I` accepted as a rotation rounded by the program.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-4;

/// A rigid transform of poses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub rotation: Matrix3<f64>,
    /// mm.
    pub translation: Vector3<f64>,
}

impl Default for Frame {
    fn default() -> Self {
        Frame::IDENTITY
    }
}

impl Frame {
    pub const IDENTITY: Frame = Frame {
        rotation: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        translation: Vector3::new(0.0, 0.0, 0.0),
    };

    /// A frame from a rotation matrix (checked, made exactly orthonormal) and a translation.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Result<Frame, String> {
        let gram = rotation.transpose() * rotation - Matrix3::identity();
        let off = gram.abs().max();
        if off.is_nan() || off > ORTHONORMAL_TOLERANCE {
            return Err(format!(
                "the matrix is not a rotation (RᵀR differs from I by {off:.2e}): scaled or \
                 sheared frames are not modelled"
            ));
        }
        if rotation.determinant() < 0.0 {
            return Err("the matrix is a reflection, not a rotation".into());
        }
        if off == 0.0 {
            // Exactly orthonormal as written (the identity, quarter turns): kept bit for bit.
            return Ok(Frame {
                rotation,
                translation,
            });
        }
        let svd = rotation.svd(true, true);
        let (u, v_t) = (svd.u.expect("asked"), svd.v_t.expect("asked"));
        Ok(Frame {
            rotation: u * v_t,
            translation,
        })
    }

    /// `TRACUT/a11,a12,a13,a14, a21,…, a34`: the APT canonical matrix, three rows of
    /// `[R | t]`.
    pub fn from_rows(v: &[f64; 12]) -> Result<Frame, String> {
        let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
        Frame::new(r, Vector3::new(v[3], v[7], v[11]))
    }

    /// `MCS/xi,xj,xk, yi,yj,yk, zi,zj,zk, x0,y0,z0`: four rows of three — the program frame's
    /// X, Y and Z axes and its origin, in the workpiece frame.
    pub fn from_axes_and_origin(v: &[f64; 12]) -> Result<Frame, String> {
        let col = |i: usize| Vector3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
        let r = Matrix3::from_columns(&[col(0), col(1), col(2)]);
        Frame::new(r, col(3))
    }

    /// NX's `MSYS/x0,y0,z0, xi,xj,xk, yi,yj,yk`: the origin and the X and Y axes (Z = X × Y).
    pub fn from_origin_and_xy(v: &[f64; 9]) -> Result<Frame, String> {
        let at = |i: usize| Vector3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
        let (x, y) = (at(1), at(2));
        Frame::new(Matrix3::from_columns(&[x, y, x.cross(&y)]), at(0))
    }

    /// `self ∘ inner`: first `inner`, then `self`.
    pub fn after(&self, inner: &Frame) -> Frame {
        Frame {
            rotation: self.rotation * inner.rotation,
            translation: self.rotation * inner.translation + self.translation,
        }
    }

    pub fn point(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// A pose `[x, y, z, i, j, k]`: the tip moved and turned, the axis turned.
    pub fn pose(&self, p: &[f64; 6]) -> [f64; 6] {
        if *self == Frame::IDENTITY {
            return *p; // bit for bit: a program without frames reads as written
        }
        let cl = self.point(Vector3::new(p[0], p[1], p[2]));
        let u = self.rotation * Vector3::new(p[3], p[4], p[5]);
        [cl.x, cl.y, cl.z, u.x, u.y, u.z]
    }
}

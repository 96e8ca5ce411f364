//! Kinematics of the table-table A/C machine (docs/model.md §5).
//!
//! Machine frame M with the spindle along `+Z_M`; `(X, Y, Z)` is the tool tip in M. The workpiece
//! frame W sits on the C table, `h_A` above the A axis. A point maps W → M by
//! `p_M = Rx(A)·(d + Rz(C)·p_W)` with `d = (0, 0, h_A)`.

use nalgebra::Vector3;
use std::f64::consts::PI;

/// Axis positions `[X, Y, Z, A, C]`: mm for X Y Z, rad for A C.
pub type Joints = [f64; 5];

/// A tool pose in the workpiece frame: tool-tip point `C_L` (mm) and unit tool axis `u`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub cl: Vector3<f64>,
    pub u: Vector3<f64>,
}

/// Sines and cosines of the rotary axes, so that hot loops can reuse them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RotaryTrig {
    pub sin_a: f64,
    pub cos_a: f64,
    pub sin_c: f64,
    pub cos_c: f64,
}

impl RotaryTrig {
    pub fn new(a: f64, c: f64) -> Self {
        let (sin_a, cos_a) = a.sin_cos();
        let (sin_c, cos_c) = c.sin_cos();
        RotaryTrig {
            sin_a,
            cos_a,
            sin_c,
            cos_c,
        }
    }
}

/// Forward kinematic transformation: `C_L^W = Rz(C)ᵀ·(Rx(A)ᵀ·(X, Y, Z) − d)`,
/// `u^W = (sin C sin A, cos C sin A, cos A)`.
#[inline]
pub fn fkt(table_height: f64, xyz: [f64; 3], t: RotaryTrig) -> Pose {
    let [x, y, z] = xyz;
    // Rx(A)ᵀ·(X, Y, Z) − d
    let py = t.cos_a * y + t.sin_a * z;
    let pz = -t.sin_a * y + t.cos_a * z - table_height;
    // Rz(C)ᵀ·p
    let cl = Vector3::new(t.cos_c * x + t.sin_c * py, -t.sin_c * x + t.cos_c * py, pz);
    let u = Vector3::new(t.sin_c * t.sin_a, t.cos_c * t.sin_a, t.cos_a);
    Pose { cl, u }
}

/// FKT of a joint vector.
pub fn fkt_joints(table_height: f64, q: &Joints) -> Pose {
    fkt(
        table_height,
        [q[0], q[1], q[2]],
        RotaryTrig::new(q[3], q[4]),
    )
}

/// Below this `|sin A|` the C axis is undefined and the previous C is held.
const SINGULAR_SIN_A: f64 = 1e-9;

/// Inverse kinematic transformation of a pose, choosing the `(A, C)` branch continuous with the
/// previous joint values `prev_ac` (rad). Of the two solutions `(A, C)` and `(−A, C + π)`, and of
/// every `C + 2πn`, the one nearest the previous sample wins; near `A = 0` C is held. With
/// `prev_ac = (0, 0)` a tool axis in the YZ plane yields `C = 0` with a signed A.
pub fn ikt(table_height: f64, pose: &Pose, prev_ac: (f64, f64)) -> Joints {
    let u = pose.u.normalize();
    let (prev_a, prev_c) = prev_ac;
    let a_abs = u.z.clamp(-1.0, 1.0).acos();
    let (a, c) = if a_abs.sin().abs() < SINGULAR_SIN_A {
        (if prev_a < 0.0 { -a_abs } else { a_abs }, prev_c)
    } else {
        let candidates = [(a_abs, u.x.atan2(u.y)), (-a_abs, (-u.x).atan2(-u.y))];
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for (a, c) in candidates {
            let c = unwrap_near(c, prev_c);
            let distance = (a - prev_a).abs() + (c - prev_c).abs();
            if distance < best.0 {
                best = (distance, a, c);
            }
        }
        (best.1, best.2)
    };
    let t = RotaryTrig::new(a, c);
    // p_M = Rx(A)·(d + Rz(C)·C_L)
    let p = pose.cl;
    let rx = t.cos_c * p.x - t.sin_c * p.y;
    let ry = t.sin_c * p.x + t.cos_c * p.y;
    let rz = p.z + table_height;
    [
        rx,
        t.cos_a * ry - t.sin_a * rz,
        t.sin_a * ry + t.cos_a * rz,
        a,
        c,
    ]
}

/// The angle `angle + 2πn` nearest `reference`.
fn unwrap_near(angle: f64, reference: f64) -> f64 {
    angle + 2.0 * PI * ((reference - angle) / (2.0 * PI)).round()
}

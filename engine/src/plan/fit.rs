//! The path a CNC's look-ahead plans through rounded points (docs/model.md §10, "Programs as posts
//! write them"): a cubic smoothing spline of the axis positions over the chord length, each
//! programmed point within the tolerance.
//!
//! **Method.** The weighted cubic smoothing spline of Reinsch (1967) minimises
//! `Σ wᵢ·(qᵢ − g(sᵢ))² + λ·∫ g''(s)² ds` for every axis, with the same weights and `λ` for all
//! five (one linear smoother: the way a pose's linear axes compensate its rotary ones survives
//! it), natural ends held exactly at the block's programmed end points (the machine rests there).
//! With weights equal to the point spacing the spline is a convolution of the points with a
//! kernel of width `ℓ = λ^¼`: the rounding noise of the last digits averages out over `ℓ`,
//! while a curve is moved by about `ℓ⁴·q''''`. Wherever a fitted pose lies further than
//! [`REFIT_SHARE`] of the tolerance from its programmed pose, the point's weight grows (×4 per
//! pass), which narrows the kernel there. A point whose weight grows without bound is
//! interpolated, and after [`MAX_PASSES`] passes the spline through every point is taken: the
//! fit always ends within the tolerance.
//!
//! Points closer than [`MERGE_SHARE`] of the tolerance to the previous knot add nothing a fit
//! within the tolerance could use and would make the system stiff; they are not knots, but
//! their deviation is checked like every other point's.

use super::spline::JointSpline;
use super::toolpath::PathTolerance;
use crate::kinematics::{fkt_joints, Joints, Pose};

/// Kernel width `ℓ` of the first pass, mm of tool-tip path: a few point spacings of a finishing
/// program (0.1–1 mm), enough to average 3-decimal rounding into a jerk far below the axes'
/// limits, small enough that a curve of 20 mm radius moves by about the default tolerance.
pub const KERNEL_MM: f64 = 1.5;
/// Share of the tolerance above which a point's weight grows in the next pass.
pub const REFIT_SHARE: f64 = 0.8;
/// Passes before the fit falls back to the spline through every point.
pub const MAX_PASSES: usize = 40;
/// Points closer than this share of the position tolerance to the previous knot are not knots.
pub const MERGE_SHARE: f64 = 0.25;

/// How far a path lies from its programmed points.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Deviation {
    /// Largest and summed tool-tip distance, mm.
    pub max_mm: f64,
    pub sum_mm: f64,
    /// Largest and summed tool-axis angle, rad.
    pub max_rad: f64,
    pub sum_rad: f64,
    /// Points measured.
    pub points: usize,
}

impl Deviation {
    pub fn add(&mut self, other: &Deviation) {
        self.max_mm = self.max_mm.max(other.max_mm);
        self.max_rad = self.max_rad.max(other.max_rad);
        self.sum_mm += other.sum_mm;
        self.sum_rad += other.sum_rad;
        self.points += other.points;
    }
}

/// A fitted block: the spline and how far it lies from the programmed points.
pub(super) struct Fit {
    pub spline: JointSpline,
    pub deviation: Deviation,
}

/// Fits the axis positions `q` at chord lengths `s` (strictly increasing) whose programmed poses
/// are `poses`, within `tolerance`.
pub(super) fn fit(
    table_height: f64,
    s: &[f64],
    q: &[Joints],
    poses: &[Pose],
    tolerance: &PathTolerance,
) -> Fit {
    let n = s.len();
    assert!(
        n >= 2 && q.len() == n && poses.len() == n,
        "one pose per point"
    );
    let tol_mm = tolerance.position_mm;
    let tol_rad = tolerance.orientation_rad();
    // Knots: every point but those within the merge distance of the previous knot (the last
    // point is always a knot; the knot it would crowd gives way).
    let mut knots: Vec<usize> = vec![0];
    for i in 1..n {
        let near = s[i] - s[*knots.last().expect("starts with 0")] < MERGE_SHARE * tol_mm;
        if near && i + 1 < n {
            continue;
        }
        if near && knots.len() > 1 {
            knots.pop();
        }
        knots.push(i);
    }
    let ks: Vec<f64> = knots.iter().map(|&i| s[i]).collect();
    let kq: Vec<Joints> = knots.iter().map(|&i| q[i]).collect();
    let m = ks.len();
    let measure = |spline: &JointSpline| -> (Deviation, Vec<f64>) {
        let mut d = Deviation {
            points: n,
            ..Deviation::default()
        };
        let ratios = (0..n)
            .map(|i| {
                let fitted = fkt_joints(table_height, &spline.eval(s[i])[0]);
                let e_mm = (fitted.cl - poses[i].cl).norm();
                let e_rad = angle(&fitted.u, &poses[i].u);
                d.max_mm = d.max_mm.max(e_mm);
                d.max_rad = d.max_rad.max(e_rad);
                d.sum_mm += e_mm;
                d.sum_rad += e_rad;
                (e_mm / tol_mm).max(e_rad / tol_rad)
            })
            .collect();
        (d, ratios)
    };
    if m == 2 {
        let spline = JointSpline::from_knots(ks, kq, vec![[0.0; 5]; 2]);
        let (deviation, _) = measure(&spline);
        return Fit { spline, deviation };
    }
    // Weights ∝ the spacing around each knot (the data term approximates ∫(q − g)² ds), so that
    // the kernel width is ℓ wherever the points are dense or sparse; `λ = ℓ⁴`.
    let h: Vec<f64> = ks.windows(2).map(|w| w[1] - w[0]).collect();
    let mut inverse_weight: Vec<f64> = (0..m)
        .map(|k| {
            if k == 0 || k == m - 1 {
                0.0 // the ends are held exactly
            } else {
                2.0 / (h[k - 1] + h[k])
            }
        })
        .collect();
    let lambda = std::env::var("OGA_KERNEL")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(KERNEL_MM)
        .powi(4);
    let mut passes = 0;
    while passes < MAX_PASSES {
        passes += 1;
        let spline = smoothing_spline(&ks, &kq, &h, &inverse_weight, lambda);
        let (deviation, ratios) = measure(&spline);
        if deviation.max_mm <= tol_mm && deviation.max_rad <= tol_rad {
            return Fit { spline, deviation };
        }
        // Tighten the knots around every point beyond the refit share: the point's own knot
        // interval and its neighbours.
        let mut boost = vec![false; m];
        let mut k = 0;
        for (i, &r) in ratios.iter().enumerate() {
            while k + 1 < m && ks[k + 1] <= s[i] {
                k += 1;
            }
            if r > REFIT_SHARE {
                boost[k.saturating_sub(1)..(k + 3).min(m)].fill(true);
            }
        }
        for (w, b) in inverse_weight.iter_mut().zip(boost) {
            if b {
                *w *= 0.25;
            }
        }
    }
    // The spline through every knot: within the tolerance at the knots by construction, and at
    // merged points by the merge distance.
    let zero = vec![0.0; m];
    let spline = smoothing_spline(&ks, &kq, &h, &zero, lambda);
    let (deviation, _) = measure(&spline);
    Fit { spline, deviation }
}

/// Angle between two unit vectors, rad (accurate for small angles, unlike `acos`).
pub(super) fn angle(a: &nalgebra::Vector3<f64>, b: &nalgebra::Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// Reinsch's smoothing spline (Green & Silverman, *Nonparametric Regression*, §2.3):
/// `(R + λ·QᵀDQ)·γ = Qᵀy`, `g = y − λ·D·Q·γ`, with `D` the inverse weights (0 holds a knot),
/// `γ` the second derivatives at the interior knots (0 at the natural ends); all five axes share
/// the pentadiagonal matrix.
struct Smoother<'a> {
    h: &'a [f64],
    d: &'a [f64],
    lambda: f64,
    factor: Pentadiagonal,
}

impl<'a> Smoother<'a> {
    fn new(h: &'a [f64], inverse_weight: &'a [f64], lambda: f64) -> Self {
        let m = h.len() + 1;
        let unknowns = m - 2;
        let d = inverse_weight;
        // Interior knot j = 1 … m−2 is unknown j−1. Q's column j: 1/h[j−1], −1/h[j−1] − 1/h[j],
        // 1/h[j] at rows j−1, j, j+1.
        let centre = |j: usize| -1.0 / h[j - 1] - 1.0 / h[j];
        let mut a0 = vec![0.0; unknowns];
        let mut a1 = vec![0.0; unknowns];
        let mut a2 = vec![0.0; unknowns];
        for j in 1..=unknowns {
            let k = j - 1;
            let c = centre(j);
            a0[k] = (h[j - 1] + h[j]) / 3.0
                + lambda
                    * (d[j - 1] / (h[j - 1] * h[j - 1]) + d[j] * c * c + d[j + 1] / (h[j] * h[j]));
            if j < unknowns {
                a1[k] = h[j] / 6.0 + lambda * (c * d[j] / h[j] + d[j + 1] / h[j] * centre(j + 1));
            }
            if j + 1 < unknowns {
                a2[k] = lambda * d[j + 1] / (h[j] * h[j + 1]);
            }
        }
        Smoother {
            h,
            d,
            lambda,
            factor: Pentadiagonal::factor(&a0, &a1, &a2),
        }
    }

    /// The smoothed values and second derivatives at the knots of the data `q`.
    fn apply(&self, q: &[Joints]) -> (Vec<Joints>, Vec<Joints>) {
        let (h, d, lambda) = (self.h, self.d, self.lambda);
        let m = q.len();
        let unknowns = m - 2;
        let centre = |j: usize| -1.0 / h[j - 1] - 1.0 / h[j];
        let mut gamma = vec![[0.0; 5]; m];
        let mut rhs = vec![0.0; unknowns];
        for ax in 0..5 {
            for j in 1..=unknowns {
                rhs[j - 1] =
                    (q[j + 1][ax] - q[j][ax]) / h[j] - (q[j][ax] - q[j - 1][ax]) / h[j - 1];
            }
            let x = self.factor.solve(&rhs);
            for j in 1..=unknowns {
                gamma[j][ax] = x[j - 1];
            }
        }
        let values: Vec<Joints> = (0..m)
            .map(|i| {
                std::array::from_fn(|ax| {
                    if d[i] == 0.0 {
                        return q[i][ax];
                    }
                    // (Q·γ)ᵢ, with γ = 0 at the ends.
                    let mut qg = 0.0;
                    if i >= 1 {
                        qg += gamma[i - 1][ax] / h[i - 1];
                    }
                    if i + 1 < m {
                        qg += gamma[i + 1][ax] / h[i];
                    }
                    if i >= 1 && i + 1 < m {
                        qg += gamma[i][ax] * centre(i);
                    }
                    q[i][ax] - lambda * d[i] * qg
                })
            })
            .collect();
        (values, gamma)
    }
}

/// The smoothing spline of `q` at the knots `s`, smoothed twice (Tukey's twicing: the
/// smoothing of what the first pass left, added back, `(2S − S²)·q`): the first pass's bias on
/// a curve, `ℓ⁴` times the fourth derivative, becomes of order `ℓ⁸`, while noise shorter than
/// `ℓ` stays removed.
fn smoothing_spline(
    s: &[f64],
    q: &[Joints],
    h: &[f64],
    inverse_weight: &[f64],
    lambda: f64,
) -> JointSpline {
    let smoother = Smoother::new(h, inverse_weight, lambda);
    let (g1, m1) = smoother.apply(q);
    let residual: Vec<Joints> = q
        .iter()
        .zip(&g1)
        .map(|(y, g)| std::array::from_fn(|ax| y[ax] - g[ax]))
        .collect();
    let (g2, m2) = smoother.apply(&residual);
    let add = |a: &[Joints], b: &[Joints]| -> Vec<Joints> {
        a.iter()
            .zip(b)
            .map(|(x, y)| std::array::from_fn(|ax| x[ax] + y[ax]))
            .collect()
    };
    JointSpline::from_knots(s.to_vec(), add(&g1, &g2), add(&m1, &m2))
}

/// The `L·D·Lᵀ` factors of a symmetric positive definite pentadiagonal matrix.
struct Pentadiagonal {
    d: Vec<f64>,
    /// `L[k+1][k]` and `L[k+2][k]`.
    l1: Vec<f64>,
    l2: Vec<f64>,
}

impl Pentadiagonal {
    /// Factors the matrix of diagonal `a0`, first and second off-diagonals `a1`, `a2`.
    fn factor(a0: &[f64], a1: &[f64], a2: &[f64]) -> Self {
        let n = a0.len();
        let (mut d, mut l1, mut l2) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for k in 0..n {
            let mut dk = a0[k];
            if k >= 1 {
                dk -= l1[k - 1] * l1[k - 1] * d[k - 1];
            }
            if k >= 2 {
                dk -= l2[k - 2] * l2[k - 2] * d[k - 2];
            }
            d[k] = dk;
            let mut off = a1[k];
            if k >= 1 {
                off -= l2[k - 1] * l1[k - 1] * d[k - 1];
            }
            l1[k] = off / dk;
            l2[k] = a2[k] / dk;
        }
        Pentadiagonal { d, l1, l2 }
    }

    fn solve(&self, b: &[f64]) -> Vec<f64> {
        let n = b.len();
        let mut z = b.to_vec();
        for k in 0..n {
            if k >= 1 {
                z[k] -= self.l1[k - 1] * z[k - 1];
            }
            if k >= 2 {
                z[k] -= self.l2[k - 2] * z[k - 2];
            }
        }
        for (z, d) in z.iter_mut().zip(&self.d) {
            *z /= d;
        }
        for k in (0..n).rev() {
            if k + 1 < n {
                z[k] -= self.l1[k] * z[k + 1];
            }
            if k + 2 < n {
                z[k] -= self.l2[k] * z[k + 2];
            }
        }
        z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pentadiagonal_solver_solves_a_known_system() {
        // A = tridiagonal-plus, x = (1, 2, 3, 4, 5).
        let a0 = [6.0, 7.0, 8.0, 7.0, 6.0];
        let a1 = [1.0, 2.0, 1.5, 0.5, 0.0];
        let a2 = [0.5, 0.25, 1.0, 0.0, 0.0];
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let at = |i: usize, j: usize| -> f64 {
            let (lo, hi) = (i.min(j), i.max(j));
            match hi - lo {
                0 => a0[lo],
                1 => a1[lo],
                2 => a2[lo],
                _ => 0.0,
            }
        };
        let b: Vec<f64> = (0..5)
            .map(|i| (0..5).map(|j| at(i, j) * x[j]).sum())
            .collect();
        let got = Pentadiagonal::factor(&a0, &a1, &a2).solve(&b);
        for (g, w) in got.iter().zip(x) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
    }

    #[test]
    fn without_smoothing_the_spline_interpolates_its_knots() {
        let s: Vec<f64> = (0..8)
            .map(|i| i as f64 * 0.7 + (i * i) as f64 * 0.05)
            .collect();
        let q: Vec<Joints> = s
            .iter()
            .map(|&x| [x.sin(), x * x, 0.0, 0.1 * x, 0.0])
            .collect();
        let h: Vec<f64> = s.windows(2).map(|w| w[1] - w[0]).collect();
        let spline = smoothing_spline(&s, &q, &h, &vec![0.0; s.len()], 10.0);
        for (x, want) in s.iter().zip(&q) {
            let got = spline.eval(*x)[0];
            for ax in 0..5 {
                assert!((got[ax] - want[ax]).abs() < 1e-12, "{got:?} vs {want:?}");
            }
        }
    }
}

//! Contour errors at the tool contact point against the reference contact path (Eqs. 1–4, 13).
//!
//! The reference contact path is built from the reference poses (FKT of the setpoints); the
//! simulated contact points from FKT of the simulated axis positions, both with the same
//! [`crate::tool`] formulas. The distance of a simulated point to a reference polyline is searched
//! in the index window `[k − N_b, k + N]` (Eq. 13) by walking from the time-aligned segment to the
//! nearest local minimum, which keeps the lookup to a few segments and never jumps to a
//! neighbouring pass of a zig-zag path.

use crate::kinematics::{fkt_joints, Joints, Pose};
use crate::tool::{feed_direction, Tool};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The index window of the distance search: `[k − behind, k + ahead]` (Eq. 13).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// `N_b`, samples behind `k`.
    pub behind: usize,
    /// `N`, samples ahead of `k` (the horizon).
    pub ahead: usize,
}

/// A polyline with its segment vectors precomputed for point projection.
#[derive(Clone, Debug, PartialEq)]
pub struct Polyline {
    points: Vec<Vector3<f64>>,
    /// `points[i+1] − points[i]`.
    edges: Vec<Vector3<f64>>,
    /// `1/‖edge‖²`, 0 for a zero-length edge.
    inv_len2: Vec<f64>,
}

/// The nearest point of a polyline to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// Squared distance, mm².
    pub distance2: f64,
    /// Segment index `i` (between vertices `i` and `i+1`).
    pub segment: usize,
    /// Position along the segment, 0 … 1.
    pub t: f64,
    /// The nearest point, mm.
    pub point: Vector3<f64>,
}

impl Polyline {
    pub fn new(points: Vec<Vector3<f64>>) -> Self {
        let edges: Vec<_> = points.windows(2).map(|w| w[1] - w[0]).collect();
        let inv_len2 = edges
            .iter()
            .map(|e| {
                let l2 = e.norm_squared();
                if l2 > 0.0 {
                    1.0 / l2
                } else {
                    0.0
                }
            })
            .collect();
        Polyline {
            points,
            edges,
            inv_len2,
        }
    }

    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    #[inline(always)]
    fn project(&self, p: &Vector3<f64>, i: usize) -> Nearest {
        let d = p - self.points[i];
        let e = &self.edges[i];
        let t = (d.dot(e) * self.inv_len2[i]).clamp(0.0, 1.0);
        let r = d - t * e;
        Nearest {
            distance2: r.norm_squared(),
            segment: i,
            t,
            point: p - r,
        }
    }

    /// Nearest point to `p` among the segments of vertices `[k − behind, k + ahead]`, found by
    /// descending from the segment ending at `k`.
    #[inline]
    pub fn nearest(&self, p: &Vector3<f64>, k: usize, window: Window) -> Nearest {
        let last_vertex = self.points.len() - 1;
        if last_vertex == 0 {
            let r = p - self.points[0];
            return Nearest {
                distance2: r.norm_squared(),
                segment: 0,
                t: 0.0,
                point: self.points[0],
            };
        }
        let lo = k.saturating_sub(window.behind);
        let hi = (k + window.ahead).min(last_vertex).max(lo + 1) - 1; // last segment index
        let lo = lo.min(hi);
        let start = k.saturating_sub(1).clamp(lo, hi);
        let mut best = self.project(p, start);
        let mut i = start;
        while i > lo {
            let c = self.project(p, i - 1);
            if c.distance2 < best.distance2 {
                best = c;
                i -= 1;
            } else {
                break;
            }
        }
        if i == start {
            while i < hi {
                let c = self.project(p, i + 1);
                if c.distance2 < best.distance2 {
                    best = c;
                    i += 1;
                } else {
                    break;
                }
            }
        }
        best
    }
}

/// Cosine of the largest angle between a simulated tool tip's direction and the reference feed
/// direction for which the simulated one is taken (30°): a tip that settles after a rest at a
/// corner moves a few micrometres in any direction, and a normal from that would swing its
/// contact point around the tool.
pub const MIN_FEED_AGREEMENT: f64 = 0.866_025_403_784_438_6;

/// Every `None` replaced by the value of the nearest `Some` (the earlier one on a tie); all
/// `None` stay so. A sample where the tool starts from rest takes the direction it leaves in,
/// not that of the move before the rest (a rapid, a link), which would put its contact point on
/// another side of the tool; a sample of a plunge takes the normal of the nearest sideways cut.
fn hold_nearest(values: Vec<Option<Vector3<f64>>>) -> Vec<Option<Vector3<f64>>> {
    let n = values.len();
    let mut before: Vec<Option<(usize, Vector3<f64>)>> = Vec::with_capacity(n);
    let mut last = None;
    for (k, d) in values.iter().enumerate() {
        if let Some(v) = d {
            last = Some((k, *v));
        }
        before.push(last);
    }
    let mut out = values;
    let mut next = None;
    for k in (0..n).rev() {
        match out[k] {
            Some(v) => next = Some((k, v)),
            None => {
                out[k] = match (before[k], next) {
                    (Some((kb, vb)), Some((ka, va))) => Some(if ka - k < k - kb { va } else { vb }),
                    (Some((_, v)), None) | (None, Some((_, v))) => Some(v),
                    (None, None) => None,
                }
            }
        }
    }
    out
}

/// The reference path of a trajectory: poses, feed directions, normals and contact points per IPO
/// sample, with the contact and tool-tip polylines.
#[derive(Clone, Debug)]
pub struct ReferencePath {
    /// Tool-tip points `C_L^r`, mm.
    pub cl: Polyline,
    /// Tool axes `u^r`.
    pub u: Vec<Vector3<f64>>,
    /// Unit feed directions `f^r` (Eq. 6).
    pub f: Vec<Vector3<f64>>,
    /// Surface normals `n^r`.
    pub n: Vec<Vector3<f64>>,
    /// Contact points `C_C^r` (Eq. 5), mm.
    pub cc: Polyline,
    /// Tool displacement `s^k = Σ‖C_L^{r,i} − C_L^{r,i−1}‖`, mm.
    pub s_mm: Vec<f64>,
    /// The finer contact path `ε_C` is measured against instead of `cc`, when there is one
    /// ([`ReferencePath::measured_against`]).
    measured: Option<Box<MeasuredPath>>,
}

/// Points per IPO sample of the planned path that `ε_C` is measured against with
/// `objective: path`, and that every report measures it against too.
pub const PATH_POINTS_PER_SAMPLE: usize = 10;

/// A contact path finer than the samples: point `k·per_sample` is sample `k`.
#[derive(Clone, Debug)]
struct MeasuredPath {
    cc: Polyline,
    /// Surface normals per point, for the sign of `ε_C`.
    n: Vec<Vector3<f64>>,
    per_sample: usize,
}

impl ReferencePath {
    /// Builds the reference path of `setpoints` (one joint vector per IPO sample).
    pub fn new(table_height: f64, tool: &Tool, setpoints: &[Joints]) -> Self {
        Self::with_feed_stride(table_height, tool, setpoints, 1)
    }

    /// As [`ReferencePath::new`] for points `stride` per IPO sample: the feed direction of point
    /// `j` is the central difference over `j ± stride`, one sample either side as Eq. 6 takes it,
    /// so the contact points at the samples are those of the samples' own path, and those
    /// between follow from the same rule. (Over neighbouring points instead, the direction
    /// would freeze ten times earlier in a deceleration, where the chord falls below the
    /// 10 µm of `feed_direction`: measured 89 µm between the two contact points at the end of a
    /// `wave` pass.)
    fn with_feed_stride(
        table_height: f64,
        tool: &Tool,
        setpoints: &[Joints],
        stride: usize,
    ) -> Self {
        let poses: Vec<_> = setpoints
            .iter()
            .map(|q| fkt_joints(table_height, q))
            .collect();
        let cl: Vec<_> = poses.iter().map(|p| p.cl).collect();
        let u: Vec<_> = poses.iter().map(|p| p.u).collect();
        let n_samples = cl.len();
        // Feed direction by central differences, one-sided at the ends; samples at rest take the
        // direction of the nearest moving sample.
        let f: Vec<Option<Vector3<f64>>> = (0..n_samples)
            .map(|k| {
                let before = &cl[k.saturating_sub(stride)];
                let after = &cl[(k + stride).min(n_samples - 1)];
                feed_direction(before, after)
            })
            .collect();
        let f = hold_nearest(f);
        let f: Vec<_> = f
            .into_iter()
            .map(|d| d.unwrap_or_else(|| Vector3::new(1.0, 0.0, 0.0)))
            .collect();
        let n = hold_nearest(f.iter().zip(&u).map(|(f, u)| Tool::normal(f, u)).collect())
            .into_iter()
            .zip(&u)
            .map(|(n, u)| n.unwrap_or(*u))
            .collect::<Vec<_>>();
        let cc: Vec<_> = (0..n_samples)
            .map(|k| tool.contact_point(&cl[k], &u[k], &n[k]))
            .collect();
        let mut s_mm = Vec::with_capacity(n_samples);
        let mut s = 0.0;
        for k in 0..n_samples {
            if k > 0 {
                s += (cl[k] - cl[k - 1]).norm();
            }
            s_mm.push(s);
        }
        ReferencePath {
            cl: Polyline::new(cl),
            u,
            f,
            n,
            cc: Polyline::new(cc),
            s_mm,
            measured: None,
        }
    }

    /// This path with `ε_C` measured against `dense`, the planned path between the samples,
    /// instead of the 6 ms polyline of the contact points: the same nearest-point walk (Eq. 13)
    /// over a window of the same time, on `dense`'s points and normals.
    pub fn measured_against(mut self, dense: &DenseReference) -> Self {
        let path = dense.path();
        self.measured = Some(Box::new(MeasuredPath {
            cc: path.cc.clone(),
            n: path.n.clone(),
            per_sample: dense.per_sample(),
        }));
        self
    }

    /// This path with `ε_C` measured against the 6 ms polyline of its contact points again,
    /// as [`ReferencePath::new`] built it.
    pub fn against_chords(&self) -> ReferencePath {
        ReferencePath {
            cl: self.cl.clone(),
            u: self.u.clone(),
            f: self.f.clone(),
            n: self.n.clone(),
            cc: self.cc.clone(),
            s_mm: self.s_mm.clone(),
            measured: None,
        }
    }

    /// Whether `ε_C` is measured against a path finer than the samples.
    pub fn is_measured_against_path(&self) -> bool {
        self.measured.is_some()
    }

    /// The nearest point of the measured contact path to a simulated contact point at sample
    /// `k`, and the surface normal there.
    #[inline]
    fn nearest_contact(
        &self,
        cc: &Vector3<f64>,
        k: usize,
        window: Window,
    ) -> (Nearest, Vector3<f64>) {
        let (polyline, normals, k, window) = match &self.measured {
            None => (&self.cc, &self.n, k, window),
            Some(m) => (
                &m.cc,
                &m.n,
                k * m.per_sample,
                Window {
                    behind: window.behind * m.per_sample,
                    ahead: window.ahead * m.per_sample,
                },
            ),
        };
        let nearest = polyline.nearest(cc, k, window);
        let vertex = nearest.segment + usize::from(nearest.t >= 0.5);
        (nearest, normals[vertex])
    }

    pub fn len(&self) -> usize {
        self.u.len()
    }

    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// Simulated contact point at sample `k` from the simulated tool tips before, at and after it
    /// and the simulated tool axis; the reference feed direction stands in while the tool rests.
    #[inline]
    pub fn simulated_contact(
        &self,
        tool: &Tool,
        k: usize,
        cl_before: &Vector3<f64>,
        cl: &Vector3<f64>,
        cl_after: &Vector3<f64>,
        u: &Vector3<f64>,
    ) -> Vector3<f64> {
        // The simulated tip's own direction, unless it rests or points elsewhere than the path
        // (settling after a rest at a corner): then the path's.
        let f = feed_direction(cl_before, cl_after)
            .filter(|f| f.dot(&self.f[k]) >= MIN_FEED_AGREEMENT)
            .unwrap_or(self.f[k]);
        let n = Tool::normal(&f, u).unwrap_or(self.n[k]);
        tool.contact_point(cl, u, &n)
    }

    /// The offset of a simulated contact point at sample `k` from its nearest point on the
    /// reference contact path, mm: `|offset| = |ε_C|`. Unlike the signed distance it is smooth in
    /// the contact point (the distance to a curve in space has two perpendicular components),
    /// so small axis moves add up in it to first order.
    #[inline]
    pub fn contour_offset(&self, cc: &Vector3<f64>, k: usize, window: Window) -> Vector3<f64> {
        cc - self.nearest_contact(cc, k, window).0.point
    }

    /// Signed contour error `ε_C` (Eq. 4) of a simulated contact point at sample `k`, mm:
    /// positive = material left (undercut), negative = gouge (overcut), by the reference normal.
    #[inline]
    pub fn contour_error(&self, cc: &Vector3<f64>, k: usize, window: Window) -> f64 {
        let (nearest, normal) = self.nearest_contact(cc, k, window);
        let side = (cc - nearest.point).dot(&normal);
        let distance = nearest.distance2.sqrt();
        if side < 0.0 {
            -distance
        } else {
            distance
        }
    }
}

/// The reference contact path between the IPO samples: the [`ReferencePath`] of the planned path
/// at `per_sample` points per sample ([`crate::plan::dense_path`]). The 6 ms polyline of the
/// samples (`objective: chords`) cuts the path's curves by its chord sag (0.1–0.35 µm on `wave`),
/// the size of sub-µm results; this measures `ε_C` against the path itself.
#[derive(Clone, Debug)]
pub struct DenseReference {
    path: ReferencePath,
    per_sample: usize,
}

impl DenseReference {
    /// `dense`: point `k·per_sample` is sample `k` of a trajectory of `samples` samples; a path
    /// that ends before (the trajectory's settling tail) is extended at its last point.
    pub fn new(
        table_height: f64,
        tool: &Tool,
        mut dense: Vec<Joints>,
        per_sample: usize,
        samples: usize,
    ) -> Self {
        let per_sample = per_sample.max(1);
        if let Some(&last) = dense.last() {
            dense.resize(samples.saturating_sub(1) * per_sample + 1, last);
        }
        DenseReference {
            path: ReferencePath::with_feed_stride(table_height, tool, &dense, per_sample),
            per_sample,
        }
    }

    /// The resampled reference path; point `k·per_sample` is sample `k`.
    pub fn path(&self) -> &ReferencePath {
        &self.path
    }

    /// Points per IPO sample.
    pub fn per_sample(&self) -> usize {
        self.per_sample
    }

    /// Signed `ε_C` (Eq. 4) of simulated contact points, one per sample ([`RunErrors::cc`]),
    /// mm; the window of Eq. 13 spans the same time as `window`.
    pub fn contour_errors(&self, cc: &[Vector3<f64>], window: Window) -> Vec<f64> {
        let window = Window {
            behind: window.behind * self.per_sample,
            ahead: window.ahead * self.per_sample,
        };
        cc.iter()
            .enumerate()
            .map(|(k, c)| self.path.contour_error(c, k * self.per_sample, window))
            .collect()
    }

    /// Chord sag of the 6 ms reference contact polyline per sample, mm: for sample `k ≥ 1` the
    /// largest distance of the path between samples `k − 1` and `k` from their chord (0 for
    /// sample 0).
    pub fn chord_sag(&self) -> Vec<f64> {
        let cc = self.path.cc.points();
        let d = self.per_sample;
        let samples = (cc.len() - 1) / d + 1;
        (0..samples)
            .map(|k| {
                if k == 0 {
                    return 0.0;
                }
                let chord = Polyline::new(vec![cc[(k - 1) * d], cc[k * d]]);
                let whole = Window {
                    behind: 0,
                    ahead: 1,
                };
                cc[(k - 1) * d + 1..k * d]
                    .iter()
                    .map(|p| chord.nearest(p, 0, whole).distance2.sqrt())
                    .fold(0.0, f64::max)
            })
            .collect()
    }
}

/// Per-sample errors of a simulated run against its reference.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunErrors {
    /// Signed contact-point contour error `ε_C` (Eq. 4), mm.
    pub eps_c: Vec<f64>,
    /// Tool-tip tracking error `e_t` (Eq. 1), mm.
    pub e_t: Vec<f64>,
    /// Tool-tip contour error `ε_L` (Eq. 2), mm.
    pub eps_l: Vec<f64>,
    /// Tool orientation error `ε_u` (Eq. 3), rad.
    pub eps_u: Vec<f64>,
    /// Simulated contact points `C_C^s`, mm.
    pub cc: Vec<Vector3<f64>>,
    /// Simulated tool tips `C_L^s`, mm.
    pub cl: Vec<Vector3<f64>>,
}

/// Evaluates every error of a simulated run (`positions`: one joint vector per IPO sample).
pub fn evaluate(
    reference: &ReferencePath,
    table_height: f64,
    tool: &Tool,
    positions: &[Joints],
    window: Window,
) -> RunErrors {
    let poses: Vec<_> = positions
        .iter()
        .map(|q| fkt_joints(table_height, q))
        .collect();
    let n = poses.len();
    let mut out = RunErrors::default();
    for k in 0..n {
        let p = &poses[k];
        let (cc, eps_c) = sample_contour_error(reference, tool, window, &poses, k);
        out.eps_c.push(eps_c);
        out.e_t.push((reference.cl.points()[k] - p.cl).norm());
        out.eps_l
            .push(reference.cl.nearest(&p.cl, k, window).distance2.sqrt());
        out.eps_u.push(p.u.angle(&reference.u[k]));
        out.cc.push(cc);
        out.cl.push(p.cl);
    }
    out
}

/// Simulated contact point and signed `ε_C` of sample `k` of a run given as poses.
#[inline]
fn sample_contour_error(
    reference: &ReferencePath,
    tool: &Tool,
    window: Window,
    poses: &[Pose],
    k: usize,
) -> (Vector3<f64>, f64) {
    let n = poses.len();
    let p = &poses[k];
    let cc = reference.simulated_contact(
        tool,
        k,
        &poses[k.saturating_sub(1)].cl,
        &p.cl,
        &poses[(k + 1).min(n - 1)].cl,
        &p.u,
    );
    (cc, reference.contour_error(&cc, k, window))
}

/// Mean `|ε_C|` over the cutting samples of a run given as poses, mm; the same arithmetic as
/// [`evaluate`], without keeping the per-sample errors.
pub fn mean_abs_contour_error(
    reference: &ReferencePath,
    tool: &Tool,
    window: Window,
    poses: &[Pose],
    cutting: &[bool],
) -> f64 {
    let (sum, count) =
        contour_error_sum(reference, tool, window, poses, 0, 0..poses.len(), cutting);
    if count == 0 {
        0.0
    } else {
        sum / count as f64
    }
}

/// `Σ |ε_C|` (mm) and the count over the cutting samples `counted` of a stretch of a run whose
/// poses are `poses`, pose `i` being sample `first + i`: the same arithmetic as [`evaluate`] on
/// each sample whose neighbours the stretch holds.
pub fn contour_error_sum(
    reference: &ReferencePath,
    tool: &Tool,
    window: Window,
    poses: &[Pose],
    first: usize,
    counted: std::ops::Range<usize>,
    cutting: &[bool],
) -> (f64, usize) {
    let mut sum = 0.0;
    let mut count = 0usize;
    for k in counted.filter(|&k| cutting[k]) {
        sum += contour_error_at(reference, tool, window, poses, first, k - first).abs();
        count += 1;
    }
    (sum, count)
}

/// Signed `ε_C` (mm) of pose `i` of a stretch of a run whose pose `i` is sample `first + i`:
/// the same arithmetic as [`evaluate`] on each sample whose neighbours the stretch holds.
#[inline]
pub fn contour_error_at(
    reference: &ReferencePath,
    tool: &Tool,
    window: Window,
    poses: &[Pose],
    first: usize,
    i: usize,
) -> f64 {
    let k = first + i;
    let p = &poses[i];
    let cc = reference.simulated_contact(
        tool,
        k,
        &poses[i.saturating_sub(1)].cl,
        &p.cl,
        &poses[(i + 1).min(poses.len() - 1)].cl,
        &p.u,
    );
    reference.contour_error(&cc, k, window)
}

/// `100·(REF − OGA)/REF` of two mean errors, %: the improvement every figure quotes; 0 when REF
/// is 0.
pub fn improvement_pct(reference: f64, oga: f64) -> f64 {
    if reference > 0.0 {
        100.0 * (reference - oga) / reference
    } else {
        0.0
    }
}

/// Summary statistics of an error over the cutting samples, µm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorSummary {
    /// Number of cutting samples counted.
    pub samples: usize,
    /// Mean of |ε|, µm.
    pub mean_abs_um: f64,
    /// Root mean square, µm.
    pub rms_um: f64,
    /// Largest |ε|, µm.
    pub max_abs_um: f64,
    /// 95th percentile of |ε| (nearest rank), µm.
    pub p95_abs_um: f64,
}

impl ErrorSummary {
    /// Statistics of `values_mm` over the samples where `cutting` is set.
    pub fn of(values_mm: &[f64], cutting: &[bool]) -> Self {
        let mut abs: Vec<f64> = values_mm
            .iter()
            .zip(cutting)
            .filter(|(_, &c)| c)
            .map(|(v, _)| v.abs() * 1000.0)
            .collect();
        if abs.is_empty() {
            return ErrorSummary::default();
        }
        let n = abs.len() as f64;
        let mean = abs.iter().sum::<f64>() / n;
        let rms = (abs.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        abs.sort_by(f64::total_cmp);
        let rank = ((0.95 * n).ceil() as usize).clamp(1, abs.len());
        ErrorSummary {
            samples: abs.len(),
            mean_abs_um: mean,
            rms_um: rms,
            max_abs_um: abs[abs.len() - 1],
            p95_abs_um: abs[rank - 1],
        }
    }
}

/// A histogram of signed values over equal bins.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Histogram {
    /// Bin edges, `bins + 1` values, in the unit of the data.
    pub edges: Vec<f64>,
    /// Count per bin; values outside the edges fall in the end bins.
    pub counts: Vec<u64>,
}

impl Histogram {
    /// Histogram of `values` over the cutting samples with `bins` equal bins on `[lo, hi]`.
    pub fn new(values: &[f64], cutting: &[bool], lo: f64, hi: f64, bins: usize) -> Self {
        let bins = bins.max(1);
        let width = (hi - lo) / bins as f64;
        let edges = (0..=bins).map(|i| lo + width * i as f64).collect();
        let mut counts = vec![0; bins];
        for (v, _) in values.iter().zip(cutting).filter(|(_, &c)| c) {
            let i = ((v - lo) / width).floor();
            let i = if i.is_finite() {
                i.clamp(0.0, (bins - 1) as f64) as usize
            } else {
                0
            };
            counts[i] += 1;
        }
        Histogram { edges, counts }
    }
}

//! Output-error least squares for one axis: Levenberg–Marquardt on scaled parameters, and the
//! covariance at the optimum.
//!
//! The residual is `r = [(x_sim − x_meas)/σx ; (i_sim − i_meas)/σi]` over all samples, where
//! `x_sim`, `i_sim` come from [`super::replay`]. Parameters are scaled by their typical size so
//! that one damping serves all of them; bounds are kept by projection.

use super::{replay, residuals, AxisRecord, Parameter};
use crate::axis::Axis;
use crate::profile::MachineProfile;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rayon::prelude::*;

/// Iterations per weighting pass.
const MAX_ITERATIONS: usize = 60;
/// Relative forward-difference step in scaled units.
const DIFF_STEP: f64 = 1e-5;
/// Eigenvalues of the normalised `JᵀJ` below this (relative to its largest) are directions
/// the data does not determine.
const MIN_EIGENVALUE: f64 = 1e-10;
/// Newey–West bandwidth for `samples` residuals: `⌈4·(N/100)^(2/9)⌉`, at least 8 samples
/// (48 ms at 6 ms), the span over which a quantised standstill or a model error stays correlated
/// at the least.
fn hac_lags(samples: usize) -> usize {
    ((4.0 * (samples as f64 / 100.0).powf(2.0 / 9.0)).ceil() as usize).max(8)
}

/// |ρ| above which two parameters are reported as not separable.
pub const MAX_CORRELATION: f64 = 0.99;

/// The fit of one axis: base profile, record, parameters and the residual weights.
pub struct Problem<'a> {
    base: &'a MachineProfile,
    axis: Axis,
    record: &'a AxisRecord,
    parameters: &'a [Parameter],
    /// Typical size of each parameter, the unit of the scaled coordinates.
    scale: Vec<f64>,
    lower: Vec<f64>,
    /// Residual weights `1/σx`, `1/σi`.
    weights: (f64, f64),
}

/// The optimum and its uncertainty.
pub struct Solution {
    pub values: Vec<f64>,
    pub std_errors: Vec<Option<f64>>,
    /// Pairs of parameter indices whose correlation exceeds [`MAX_CORRELATION`].
    pub correlated: Vec<(usize, usize)>,
    pub iterations: usize,
}

impl<'a> Problem<'a> {
    pub fn new(
        base: &'a MachineProfile,
        axis: Axis,
        record: &'a AxisRecord,
        parameters: &'a [Parameter],
    ) -> Self {
        let p = &base.axes[axis];
        let scale: Vec<f64> = parameters
            .iter()
            .map(|&q| q.get(base, axis).abs().max(q.scale_floor(p)))
            .collect();
        let lower = parameters
            .iter()
            .zip(&scale)
            .map(|(q, &s)| q.lower_bound(s))
            .collect();
        // First pass: each block weighted by the size of what it measures.
        let r = residuals(record, &replay(base, axis, record));
        let weights = (
            1.0 / r.rms_tracking_error.max(1e-12),
            1.0 / r.rms_measured_current_a.unwrap_or(1.0).max(1e-6),
        );
        Problem {
            base,
            axis,
            record,
            parameters,
            scale,
            lower,
            weights,
        }
    }

    fn profile(&self, values: &[f64]) -> MachineProfile {
        let mut profile = self.base.clone();
        for (p, &v) in self.parameters.iter().zip(values) {
            p.set(&mut profile, self.axis, v);
        }
        profile
    }

    /// The weighted residual vector at `values` (unscaled).
    fn residual(&self, values: &[f64]) -> DVector<f64> {
        let sim = replay(&self.profile(values), self.axis, self.record);
        let (wx, wi) = self.weights;
        let positions = sim
            .iter()
            .zip(&self.record.positions)
            .map(|(s, m)| wx * (s.position - m));
        match &self.record.currents {
            Some(c) => DVector::from_iterator(
                2 * sim.len(),
                positions.chain(sim.iter().zip(c).map(|(s, m)| wi * (s.current - m))),
            ),
            None => DVector::from_iterator(sim.len(), positions),
        }
    }

    /// `½‖r‖²` at `values`; infinite where the simulation diverges.
    pub fn cost(&self, values: &[f64]) -> f64 {
        let c = 0.5 * self.residual(values).norm_squared();
        if c.is_finite() {
            c
        } else {
            f64::INFINITY
        }
    }

    fn unscale(&self, u: &DVector<f64>) -> Vec<f64> {
        u.iter()
            .zip(&self.scale)
            .zip(&self.lower)
            .map(|((&u, &s), &lo)| (u * s).max(lo))
            .collect()
    }

    /// Forward-difference Jacobian of the residual in scaled coordinates; one replay per column,
    /// in parallel.
    fn jacobian(&self, u: &DVector<f64>, r: &DVector<f64>) -> DMatrix<f64> {
        let columns: Vec<DVector<f64>> = (0..u.len())
            .into_par_iter()
            .map(|i| {
                let mut v = u.clone();
                let h = DIFF_STEP * u[i].abs().max(1.0);
                v[i] += h;
                (self.residual(&self.unscale(&v)) - r) / h
            })
            .collect();
        DMatrix::from_columns(&columns)
    }

    /// Levenberg–Marquardt from `initial`, in up to three passes.
    ///
    /// 1. Position alone, when the trace has a current. The current sampled at the end of an IPO
    ///    period carries the velocity loop's ripple from the 2 ms position updates, and its
    ///    phase at that instant turns with `J`: along `J` the current's cost has narrow minima
    ///    side by side (measured: `Z` with `J` 0.0034, `B` 0, `Tc` 0.2 has one at 0.0030; the
    ///    true one is ±2 % wide), while the position's cost is smooth with one minimum. The
    ///    position puts `J` in the right basin.
    /// 2. Both blocks, each weighted by the size of what it measures.
    /// 3. Both blocks, each reweighted by the RMS it kept after pass 2, so position and current
    ///    count as their noise.
    pub fn solve(mut self, initial: &[f64]) -> Solution {
        let mut u = DVector::from_iterator(
            initial.len(),
            initial.iter().zip(&self.scale).map(|(v, s)| v / s),
        );
        let mut iterations = 0;
        if self.record.currents.is_some() {
            let weights = self.weights;
            self.weights.1 = 0.0;
            iterations += self.minimise(&mut u);
            self.weights = weights;
        }
        iterations += self.minimise(&mut u);
        let fit = residuals(
            self.record,
            &replay(&self.profile(&self.unscale(&u)), self.axis, self.record),
        );
        self.weights = (
            1.0 / fit
                .rms_position
                .max(1e-6 * fit.rms_tracking_error)
                .max(1e-15),
            1.0 / fit
                .rms_current_a
                .zip(fit.rms_measured_current_a)
                .map_or(1.0, |(r, m)| r.max(1e-6 * m))
                .max(1e-12),
        );
        iterations += self.minimise(&mut u);
        let values = self.unscale(&u);
        let (std_errors, correlated) = self.uncertainty(&u);
        Solution {
            values,
            std_errors,
            correlated,
            iterations,
        }
    }

    fn minimise(&self, u: &mut DVector<f64>) -> usize {
        let mut lambda = 1e-3;
        let mut r = self.residual(&self.unscale(u));
        let mut cost = 0.5 * r.norm_squared();
        for iteration in 1..=MAX_ITERATIONS {
            let j = self.jacobian(u, &r);
            let g = j.tr_mul(&r);
            let h = j.tr_mul(&j);
            let floor = 1e-12 * h.diagonal().max().max(f64::MIN_POSITIVE);
            let mut accepted = None;
            for _ in 0..12 {
                let mut a = h.clone();
                for i in 0..a.nrows() {
                    a[(i, i)] += lambda * h[(i, i)].max(floor);
                }
                let Some(chol) = a.clone().cholesky() else {
                    lambda *= 4.0;
                    continue;
                };
                let mut step = -chol.solve(&g);
                // A parameter at its bound that the step pushes outward is held there (active
                // set); the others are solved again without it, so a bound does not stall the
                // iteration (a projected full step need not descend).
                let blocked: Vec<usize> = (0..u.len())
                    .filter(|&i| u[i] <= self.lower[i] / self.scale[i] + 1e-12 && step[i] < 0.0)
                    .collect();
                if !blocked.is_empty() {
                    let mut reduced = a.clone();
                    let mut rhs = g.clone();
                    for &i in &blocked {
                        reduced.row_mut(i).fill(0.0);
                        reduced.column_mut(i).fill(0.0);
                        reduced[(i, i)] = 1.0;
                        rhs[i] = 0.0;
                    }
                    if let Some(c) = reduced.cholesky() {
                        step = -c.solve(&rhs);
                    }
                }
                let trial = self.project(&(&*u + &step));
                let r_trial = self.residual(&self.unscale(&trial));
                let c_trial = 0.5 * r_trial.norm_squared();
                if c_trial.is_finite() && c_trial < cost {
                    accepted = Some((trial, r_trial, c_trial));
                    lambda = (lambda / 3.0).max(1e-12);
                    break;
                }
                lambda *= 4.0;
            }
            let Some((trial, r_trial, c_trial)) = accepted else {
                return iteration;
            };
            let moved = (&trial - &*u).norm();
            let gain = cost - c_trial;
            *u = trial;
            r = r_trial;
            cost = c_trial;
            if gain <= 1e-12 * cost || moved <= 1e-10 * u.norm().max(1.0) {
                return iteration;
            }
        }
        MAX_ITERATIONS
    }

    fn project(&self, u: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(
            u.len(),
            u.iter()
                .zip(&self.scale)
                .zip(&self.lower)
                .map(|((&u, &s), &lo)| u.max(lo / s)),
        )
    }

    /// Standard errors from sandwiches `H⁻¹·S·H⁻¹` (`H = JᵀJ`, `gₖ = Jₖᵀ·rₖ` the per-sample
    /// scores), in the parameters' units: the larger of `S` = the Newey–West long-run covariance
    /// of the scores (Bartlett weights over [`hac_lags`] lags) and `S` = the scores summed per
    /// recorded position value. Residuals of a recorded trace are not white: model error is
    /// smooth in time, and an encoder's quantisation error repeats wherever the axis passes the
    /// same count, so `s²·H⁻¹` would claim too much (measured on `wave --passes 10` with a
    /// 20-bit encoder: errors up to 4.8 σ). A parameter with weight in a direction the data
    /// does not determine gets `None`.
    fn uncertainty(&self, u: &DVector<f64>) -> (Vec<Option<f64>>, Vec<(usize, usize)>) {
        let r = self.residual(&self.unscale(u));
        let j = self.jacobian(u, &r);
        let n = u.len();
        let h = j.tr_mul(&j);
        let d: Vec<f64> = (0..n)
            .map(|i| {
                let hii = h[(i, i)];
                if hii > 0.0 {
                    1.0 / hii.sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        let normalised = DMatrix::from_fn(n, n, |i, k| d[i] * h[(i, k)] * d[k]);
        let eigen = SymmetricEigen::new(normalised);
        let largest = eigen.eigenvalues.max().max(f64::MIN_POSITIVE);
        let mut inverse = DMatrix::zeros(n, n);
        let mut undetermined = vec![false; n];
        for (k, &lambda) in eigen.eigenvalues.iter().enumerate() {
            let v = eigen.eigenvectors.column(k);
            if lambda > MIN_EIGENVALUE * largest {
                inverse += v * v.transpose() / lambda;
            } else {
                for i in 0..n {
                    undetermined[i] |= v[i].abs() > 0.1;
                }
            }
        }
        // Scores per sample, in the normalised coordinates: position and current rows of one
        // sample are summed, since both come from the same instant.
        let samples = self.record.len();
        let blocks = r.len() / samples;
        let scores: Vec<DVector<f64>> = (0..samples)
            .map(|k| {
                DVector::from_fn(n, |i, _| {
                    (0..blocks)
                        .map(|b| j[(b * samples + k, i)] * r[b * samples + k])
                        .sum::<f64>()
                        * d[i]
                })
            })
            .collect();
        let lags = hac_lags(samples);
        let mut long_run = DMatrix::zeros(n, n);
        for lag in 0..=lags {
            let weight = 1.0 - lag as f64 / (lags + 1) as f64;
            let mut gamma = DMatrix::zeros(n, n);
            for k in lag..samples {
                gamma += &scores[k] * scores[k - lag].transpose();
            }
            if lag == 0 {
                long_run += gamma;
            } else {
                long_run += (&gamma + gamma.transpose()) * weight;
            }
        }
        // A quantised encoder gives the same error wherever the axis passes the same count, so
        // on a repeated path (ten passes of `wave`) the errors repeat at the path's period, far
        // beyond any time lag: cluster the scores by the recorded position value as well.
        let mut clusters: std::collections::BTreeMap<u64, DVector<f64>> = Default::default();
        for (k, g) in scores.iter().enumerate() {
            *clusters
                .entry(self.record.positions[k].to_bits())
                .or_insert_with(|| DVector::zeros(n)) += g;
        }
        let mut clustered = DMatrix::zeros(n, n);
        for g in clusters.values() {
            clustered += g * g.transpose();
        }
        let over_time = &inverse * long_run * &inverse;
        let over_counts = &inverse * clustered * &inverse;
        // Each parameter keeps the larger of the two variances (and the time-correlated
        // covariance for the correlations).
        let mut cov = over_time.clone();
        for i in 0..n {
            cov[(i, i)] = over_time[(i, i)].max(over_counts[(i, i)]);
        }
        let std_errors = (0..n)
            .map(|i| {
                (d[i] > 0.0 && !undetermined[i]).then(|| cov[(i, i)].sqrt() * d[i] * self.scale[i])
            })
            .collect();
        let mut correlated = Vec::new();
        for i in 0..n {
            for k in i + 1..n {
                let rho = cov[(i, k)] / (cov[(i, i)] * cov[(k, k)]).sqrt();
                if !undetermined[i] && !undetermined[k] && rho.abs() > MAX_CORRELATION {
                    correlated.push((i, k));
                }
            }
        }
        (std_errors, correlated)
    }
}

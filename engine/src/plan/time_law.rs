//! One block's time law (DESIGN §10, steps 2–4): the feed-limit curve on a fine grid in `s`,
//! forward and backward passes in the `(s, ṡ)` plane, and the moving average of `s(t)`.

use super::spline::JointSpline;
use super::toolpath::MAX_SAMPLES;
use crate::profile::FieldError;

/// Share of each axis limit granted to the path-geometry terms (`q'ṡ`, `q''ṡ²`, `q'''ṡ³`).
const GEOMETRY_SHARE: [f64; 3] = [1.0, 0.9, 0.9];
/// Share of each axis limit granted to the tangential terms (`q's̈`, `q's⃛`).
const TANGENTIAL_SHARE: [f64; 2] = [0.5, 0.3];
/// Fine-grid spacing of the feed-limit curve, mm.
const GRID_MM: f64 = 0.02;
/// Most cells of one block's fine grid (a block of 100 m at [`GRID_MM`]).
const MAX_CELLS: usize = 5_000_000;

/// One block being planned.
pub(super) struct BlockPlan {
    pub(super) spline: JointSpline,
    pub(super) cutting: bool,
    /// Programmed feed, mm/s.
    pub(super) feed: f64,
    /// Fine grid in `s`: spacing and the feed-limit curve, mm/s.
    ds: f64,
    pub(super) feed_limit: Vec<f64>,
    /// Tangential acceleration bound, mm/s².
    pub(super) tangential_acc: f64,
    /// Tangential jerk bound, mm/s³.
    pub(super) tangential_jerk: f64,
}

impl BlockPlan {
    /// The block's feed-limit curve; refused when its fine grid would exceed [`MAX_CELLS`].
    pub(super) fn new(
        spline: JointSpline,
        cutting: bool,
        feed: f64,
        lim: &[[f64; 3]; 5],
    ) -> Result<Self, FieldError> {
        let length = spline.length();
        let cells = (length / GRID_MM).ceil();
        if cells.is_nan() || cells > MAX_CELLS as f64 {
            return Err(FieldError::new(
                "blocks",
                format!(
                    "a block is {length:.0} mm long; the planner takes at most {:.0} mm per block",
                    MAX_CELLS as f64 * GRID_MM
                ),
            ));
        }
        let cells = (cells as usize).max(8);
        let ds = length / cells as f64;
        let mut max_slope = [0.0_f64; 5];
        let feed_limit = (0..=cells)
            .map(|i| {
                let d = spline.eval(ds * i as f64);
                let mut v = feed;
                for ax in 0..5 {
                    let [vm, am, jm] = lim[ax];
                    max_slope[ax] = max_slope[ax].max(d[1][ax].abs());
                    v = v
                        .min(GEOMETRY_SHARE[0] * vm / d[1][ax].abs())
                        .min((GEOMETRY_SHARE[1] * am / d[2][ax].abs()).sqrt())
                        .min((GEOMETRY_SHARE[2] * jm / d[3][ax].abs()).cbrt());
                }
                v
            })
            .collect();
        let mut tangential_acc = f64::INFINITY;
        let mut tangential_jerk = f64::INFINITY;
        for ax in 0..5 {
            if max_slope[ax] > 0.0 {
                tangential_acc =
                    tangential_acc.min(TANGENTIAL_SHARE[0] * lim[ax][1] / max_slope[ax]);
                tangential_jerk =
                    tangential_jerk.min(TANGENTIAL_SHARE[1] * lim[ax][2] / max_slope[ax]);
            }
        }
        // Balance acceleration against the length of the jerk-limiting filter `2·a/j`.
        let tangential_acc = tangential_acc.min((tangential_jerk * feed).sqrt());
        Ok(BlockPlan {
            spline,
            cutting,
            feed,
            ds,
            feed_limit,
            tangential_acc,
            tangential_jerk,
        })
    }

    /// The arc-length samples `s(k·Ts)` of the planned time law, starting and ending at rest;
    /// refused when it would last more than [`MAX_SAMPLES`] samples (its duration is known
    /// before anything is allocated for it).
    pub(super) fn time_law(&self, ts: f64, fine_per_ipo: usize) -> Result<Vec<f64>, FieldError> {
        let n = self.feed_limit.len();
        let a = self.tangential_acc;
        let two_a_ds = 2.0 * a * self.ds;
        let mut v = self.feed_limit.clone();
        v[0] = 0.0;
        v[n - 1] = 0.0;
        for i in 1..n {
            v[i] = v[i].min((v[i - 1] * v[i - 1] + two_a_ds).sqrt());
        }
        for i in (0..n - 1).rev() {
            v[i] = v[i].min((v[i + 1] * v[i + 1] + two_a_ds).sqrt());
        }
        let duration: f64 = (0..n - 1)
            .map(|i| 2.0 * self.ds / (v[i] + v[i + 1]))
            .sum::<f64>()
            + 2.0 * a / self.tangential_jerk;
        if duration.is_nan() || duration / ts > MAX_SAMPLES as f64 {
            return Err(FieldError::new(
                "blocks",
                format!(
                    "a block would take {duration:.0} s to run; a job plans at most \
                     {MAX_SAMPLES} samples ({:.0} s)",
                    MAX_SAMPLES as f64 * ts
                ),
            ));
        }
        // s(t) on a fine time grid, constant acceleration within each grid cell.
        let dt = ts / fine_per_ipo as f64;
        let mut s_fine = vec![0.0];
        let mut t_cell_start = 0.0;
        let mut t = dt;
        for i in 0..n - 1 {
            let (v0, v1) = (v[i], v[i + 1]);
            let duration = 2.0 * self.ds / (v0 + v1);
            let acc = (v1 * v1 - v0 * v0) / (2.0 * self.ds);
            while t < t_cell_start + duration {
                let tau = t - t_cell_start;
                s_fine.push(self.ds * i as f64 + v0 * tau + 0.5 * acc * tau * tau);
                t += dt;
            }
            t_cell_start += duration;
        }
        let length = self.spline.length();
        s_fine.push(length);
        // Moving average of s(t): jerk ≤ 2·a/T with T = 2·a/j.
        let taps = ((2.0 * a / self.tangential_jerk / dt).ceil() as usize).max(1);
        let total = s_fine.len() + taps - 1;
        let mut filtered = Vec::with_capacity(total + fine_per_ipo);
        let mut sum = 0.0;
        for i in 0..total {
            sum += *s_fine.get(i).unwrap_or(&length);
            if i >= taps {
                sum -= s_fine[i - taps];
            }
            filtered.push((sum / taps as f64).clamp(0.0, length));
        }
        *filtered.last_mut().expect("non-empty") = length;
        while (filtered.len() - 1) % fine_per_ipo != 0 {
            filtered.push(length);
        }
        Ok(filtered.into_iter().step_by(fine_per_ipo).collect())
    }

    /// Marks the feed-limit cells within `radius_mm` of `s` in `mask`.
    pub(super) fn mark_near(&self, s: f64, radius_mm: f64, mask: &mut [bool]) {
        let lo = ((s - radius_mm) / self.ds).floor().max(0.0) as usize;
        let hi = (((s + radius_mm) / self.ds).ceil() as usize).min(self.feed_limit.len() - 1);
        mask[lo..=hi].fill(true);
    }
}

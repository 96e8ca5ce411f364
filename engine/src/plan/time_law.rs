//! One block's time law (docs/model.md §10, steps 2–4): the feed-limit curve on a fine grid in `s`,
//! forward and backward passes in the `(s, ṡ)` plane, and the moving average of `s(t)`.

use super::spline::JointSpline;
use super::toolpath::MAX_SAMPLES;
use crate::axis::Axis;
use crate::error::FieldError;
use crate::kinematics::fkt_joints;
use crate::plan::Kinematic;
use crate::tool::MIN_TILT_SIN;

/// What bounds a cell of the feed-limit curve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Bound {
    Feed,
    Axis(Axis, Kinematic),
    /// Lowered by the check of the sampled setpoints.
    Sampled,
}

impl Bound {
    pub(super) fn name(self) -> String {
        match self {
            Bound::Feed => "feed".into(),
            Bound::Axis(a, k) => format!("{a} {}", k.name()),
            Bound::Sampled => "sampled check".into(),
        }
    }
}

/// Share of each axis limit granted to the path-geometry terms (`q'ṡ`, `q''ṡ²`, `q'''ṡ³`).
const GEOMETRY_SHARE: [f64; 3] = [1.0, 0.9, 0.9];
/// Share of each axis limit granted to the tangential terms (`q's̈`, `q's⃛`).
const TANGENTIAL_SHARE: [f64; 2] = [0.5, 0.3];
/// Fine-grid spacing of the feed-limit curve, mm.
const GRID_MM: f64 = 0.02;
/// Half the chord over which [`BlockPlan::plunges_at`] takes the path's direction, mm.
const PLUNGE_PROBE_MM: f64 = 0.01;
/// Most cells of one block's fine grid (a block of 100 m at [`GRID_MM`]).
const MAX_CELLS: usize = 5_000_000;

/// The programmed feed along a block: one feed, or one per move.
#[derive(Clone, Debug)]
pub(super) enum Feeds {
    /// Every move at this feed, mm/s.
    Constant(f64),
    /// Moves ending at these chord lengths (increasing, the last one the block's length) with
    /// these feeds, mm/s.
    PerMove { ends: Vec<f64>, feeds: Vec<f64> },
}

impl Feeds {
    /// The highest programmed feed, mm/s.
    pub(super) fn max(&self) -> f64 {
        match self {
            Feeds::Constant(f) => *f,
            Feeds::PerMove { feeds, .. } => feeds.iter().cloned().fold(0.0, f64::max),
        }
    }

    /// The programmed feed at `s` (at a move's end, the lower of the two moves' feeds), mm/s;
    /// `cursor` walks the moves for increasing `s`.
    fn at(&self, s: f64, cursor: &mut usize) -> f64 {
        match self {
            Feeds::Constant(f) => *f,
            Feeds::PerMove { ends, feeds } => {
                while *cursor + 1 < ends.len() && ends[*cursor] < s {
                    *cursor += 1;
                }
                let here = feeds[*cursor];
                if ends[*cursor] == s && *cursor + 1 < feeds.len() {
                    here.min(feeds[*cursor + 1])
                } else {
                    here
                }
            }
        }
    }

    /// The programmed feed of the move at `s`, mm/s.
    pub(super) fn of_move_at(&self, s: f64) -> f64 {
        match self {
            Feeds::Constant(f) => *f,
            Feeds::PerMove { ends, feeds } => {
                let i = ends.partition_point(|&e| e < s).min(feeds.len() - 1);
                feeds[i]
            }
        }
    }
}

/// How the tangential acceleration and jerk of the time law are bounded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Tangential {
    /// One bound for the whole block, from the steepest slope `|q'|` of each axis anywhere on it:
    /// right for a block of one pass.
    Block,
    /// A bound per cell from the slopes there, with one filter length for the block: a block of
    /// a whole program section, whose steepest rotary move must not slow down every other move.
    Local,
}

/// One block being planned.
pub(super) struct BlockPlan {
    pub(super) spline: JointSpline,
    pub(super) cutting: bool,
    /// Programmed feed, mm/s.
    pub(super) feeds: Feeds,
    /// Fine grid in `s`: spacing and the feed-limit curve, mm/s.
    ds: f64,
    pub(super) feed_limit: Vec<f64>,
    /// Tangential acceleration bound per cell of the fine grid, mm/s².
    pub(super) tangential_acc: Vec<f64>,
    /// Tangential jerk bound, mm/s³, and the acceleration it is balanced against, mm/s²: the
    /// moving-average filter of the time law lasts `2·a/j`.
    tangential_jerk: f64,
    filter_acc: f64,
    tangential: Tangential,
    /// What bounds each cell of the feed-limit curve.
    binding: Vec<Bound>,
}

impl BlockPlan {
    /// The block's feed-limit curve; refused when its fine grid would exceed [`MAX_CELLS`].
    pub(super) fn new(
        spline: JointSpline,
        cutting: bool,
        feeds: Feeds,
        lim: &[[f64; 3]; 5],
        tangential: Tangential,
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
        let mut slopes = Vec::with_capacity(cells + 1);
        let mut cursor = 0;
        let mut binding = Vec::with_capacity(cells + 1);
        let feed_limit = (0..=cells)
            .map(|i| {
                let d = spline.eval(ds * i as f64);
                let mut v = feeds.at(ds * i as f64, &mut cursor);
                let mut bound = Bound::Feed;
                let mut slope = [0.0; 5];
                for ax in 0..5 {
                    let [vm, am, jm] = lim[ax];
                    max_slope[ax] = max_slope[ax].max(d[1][ax].abs());
                    slope[ax] = d[1][ax].abs();
                    let terms = [
                        GEOMETRY_SHARE[0] * vm / d[1][ax].abs(),
                        (GEOMETRY_SHARE[1] * am / d[2][ax].abs()).sqrt(),
                        (GEOMETRY_SHARE[2] * jm / d[3][ax].abs()).cbrt(),
                    ];
                    for (term, kinematic) in terms.into_iter().zip(Kinematic::ALL) {
                        if term < v {
                            bound = Bound::Axis(Axis::ALL[ax], kinematic);
                        }
                        v = v.min(term);
                    }
                }
                if tangential == Tangential::Local {
                    slopes.push(slope);
                }
                binding.push(bound);
                v
            })
            .collect::<Vec<f64>>();
        // The bounds of the tangential terms `q'·s̈ ≤ share·A`, `q'·s⃛ ≤ share·J` for slopes `q'`.
        let bounds = |slope: &[f64; 5]| {
            let (mut acc, mut jerk) = (f64::INFINITY, f64::INFINITY);
            for ax in 0..5 {
                if slope[ax] > 0.0 {
                    acc = acc.min(TANGENTIAL_SHARE[0] * lim[ax][1] / slope[ax]);
                    jerk = jerk.min(TANGENTIAL_SHARE[1] * lim[ax][2] / slope[ax]);
                }
            }
            (acc, jerk)
        };
        let feed = feeds.max();
        let (tangential_acc, tangential_jerk, filter_acc) = match tangential {
            Tangential::Block => {
                let (acc, jerk) = bounds(&max_slope);
                // Balance acceleration against the length of the jerk-limiting filter `2·a/j`.
                let acc = acc.min((jerk * feed).sqrt());
                (vec![acc; cells + 1], jerk, acc)
            }
            Tangential::Local => {
                // One filter length `T = 2·a/j` for the block: the median of what each cell
                // would balance to. Each cell's acceleration then keeps `2·a/T` within its own
                // jerk bound.
                let cell_bounds: Vec<(f64, f64)> = slopes.iter().map(bounds).collect();
                let mut balanced: Vec<(f64, f64, f64)> = cell_bounds
                    .iter()
                    .zip(&feed_limit)
                    .map(|(&(a, j), &v)| {
                        let a = a.min((j * v.min(feed)).sqrt());
                        (2.0 * a / j, a, j)
                    })
                    .filter(|(t, _, _)| t.is_finite() && *t > 0.0)
                    .collect();
                balanced.sort_by(|x, y| x.0.total_cmp(&y.0));
                let (filter_s, acc, jerk) = balanced
                    .get(balanced.len() / 2)
                    .copied()
                    .unwrap_or((1.0, 1.0, 2.0));
                let cells: Vec<f64> = cell_bounds
                    .iter()
                    .map(|&(a, j)| a.min(j * filter_s / 2.0))
                    .collect();
                (cells, jerk, acc)
            }
        };
        Ok(BlockPlan {
            spline,
            cutting,
            feeds,
            ds,
            feed_limit,
            tangential_acc,
            tangential_jerk,
            filter_acc,
            tangential,
            binding,
        })
    }

    /// Length of the jerk-limiting filter, s.
    fn filter_s(&self) -> f64 {
        2.0 * self.filter_acc / self.tangential_jerk
    }

    /// The arc-length samples `s(k·Ts)` of the planned time law, starting and ending at rest;
    /// refused when it would last more than [`MAX_SAMPLES`] samples (its duration is known
    /// before anything is allocated for it).
    pub(super) fn time_law(&self, ts: f64, fine_per_ipo: usize) -> Result<Vec<f64>, FieldError> {
        let n = self.feed_limit.len();
        let a = &self.tangential_acc;
        let mut v = self.feed_limit.clone();
        v[0] = 0.0;
        v[n - 1] = 0.0;
        // A cell's acceleration bound holds over the cell that reaches it.
        for i in 1..n {
            v[i] = v[i].min((v[i - 1] * v[i - 1] + 2.0 * a[i - 1].min(a[i]) * self.ds).sqrt());
        }
        for i in (0..n - 1).rev() {
            v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * a[i].min(a[i + 1]) * self.ds).sqrt());
        }
        let duration: f64 = (0..n - 1)
            .map(|i| 2.0 * self.ds / (v[i] + v[i + 1]))
            .sum::<f64>()
            + self.filter_s();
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
        let taps = ((self.filter_s() / dt).ceil() as usize).max(1);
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

    /// Lowers the tangential bounds where `mask` is set, when lowering the feed limit there did
    /// not meet the axes' limits: the whole block's (one bound), or the marked cells' (one per
    /// cell; their acceleration, and with it the jerk `2·a/T` of the filter there).
    pub(super) fn lower_tangential(&mut self, mask: &[bool]) {
        match self.tangential {
            Tangential::Block => {
                self.tangential_acc.iter_mut().for_each(|a| *a *= 0.85);
                self.filter_acc *= 0.85;
                self.tangential_jerk *= 0.85;
            }
            Tangential::Local => {
                for (a, _) in self.tangential_acc.iter_mut().zip(mask).filter(|(_, &m)| m) {
                    *a *= 0.85;
                }
            }
        }
    }

    /// Lowers the feed limit by 5 % where `mask` is set (the check of the sampled setpoints
    /// found a limit exceeded near there).
    pub(super) fn lower_feed_limit(&mut self, mask: &[bool]) {
        for ((v, bound), _) in self
            .feed_limit
            .iter_mut()
            .zip(&mut self.binding)
            .zip(mask)
            .filter(|(_, &m)| m)
        {
            *v *= 0.95;
            *bound = Bound::Sampled;
        }
    }

    /// What bounds the slowest cell in `[s0, s1]`, or `None` when a move there runs at
    /// `mean_speed` (mm/s) well below every cell's limit: the tangential acceleration bounds it.
    pub(super) fn bound_over(&self, s0: f64, s1: f64, mean_speed: f64) -> Option<Bound> {
        let last = self.feed_limit.len() - 1;
        let lo = ((s0 / self.ds).floor().max(0.0) as usize).min(last);
        let hi = ((s1 / self.ds).ceil().max(0.0) as usize).min(last);
        let (i, v) = (lo..=hi)
            .map(|i| (i, self.feed_limit[i]))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        // A move bound by its own feed but slower than it accelerates or decelerates.
        (mean_speed >= 0.9 * v && self.binding[i] != Bound::Feed).then_some(self.binding[i])
    }

    /// Whether the tool tip moves within [`crate::tool::MIN_TILT_DEG`] of the tool axis at `s`: a plunge or
    /// a retract, where Eq. 5 defines no contact point.
    pub(super) fn plunges_at(&self, table_height: f64, s: f64) -> bool {
        let length = self.spline.length();
        let (a, b) = (
            (s - PLUNGE_PROBE_MM).max(0.0),
            (s + PLUNGE_PROBE_MM).min(length),
        );
        let p = |x: f64| fkt_joints(table_height, &self.spline.eval(x)[0]);
        let (before, after, here) = (p(a), p(b), p(s.clamp(0.0, length)));
        let d = after.cl - before.cl;
        let norm = d.norm();
        norm > 0.0 && d.cross(&here.u).norm() < MIN_TILT_SIN * norm
    }

    /// Marks the feed-limit cells within `radius_mm` of `s` in `mask`.
    pub(super) fn mark_near(&self, s: f64, radius_mm: f64, mask: &mut [bool]) {
        let lo = ((s - radius_mm) / self.ds).floor().max(0.0) as usize;
        let hi = (((s + radius_mm) / self.ds).ceil() as usize).min(self.feed_limit.len() - 1);
        mask[lo..=hi].fill(true);
    }
}

//! `K*` of a long part (docs/model.md §9 at scale): the grid search on representative windows of the
//! trajectory, each axis's KP × KF grid searched coarse to fine, `K*` checked on the whole.
//!
//! The full method simulates every axis over the whole trajectory once per grid value and
//! scores whole-trajectory contours in a coordinate descent whose sweeps scan each axis's whole
//! grid: its cost grows with samples × grid values, 212 884 whole-path evaluations for the
//! first 130 lines of LinuxCNC's impeller, about 8 h for the whole part. Here:
//!
//! 1. **Windows.** The trajectory is cut into windows of [`WINDOW_SAMPLES`]; those with the
//!    largest share of the contour error at the starting gains are kept until they hold
//!    [`ERROR_SHARE`] of it or [`MAX_WINDOW_SAMPLES`] samples. A window is simulated from the
//!    starting gains' state [`WARMUP_SAMPLES`] before it: with constant gains the state forgets
//!    where it came from within a few loop time constants (tens of milliseconds), so each window
//!    is independent of the others.
//! 2. **Coarse to fine.** Each axis's grid is scanned on every few values, then refined by a
//!    pattern search on the full grid from the best: about [`COARSE_POINTS`] plus a few dozen
//!    evaluations per axis per sweep instead of the whole grid. Responses are simulated only for
//!    the grid values visited, and kept.
//! 3. **Check.** `K*` and the starting gains are scored on the whole trajectory once each; the
//!    report gives both beside the windows' figure.

use super::{Calibration, CalibrationCheck, KF_STEP, KP_STEP};
use crate::axis::Gains;
use crate::axis::{Axis, PerAxis};
use crate::contour::contour_error_sum;
use crate::drive::DriveState;
use crate::kinematics::{fkt, Pose, RotaryTrig};
use crate::search::Case;
use crate::trajectory::Machine;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Mutex;

/// Samples of one window (6 s at 6 ms).
pub const WINDOW_SAMPLES: usize = 1000;
/// Samples simulated before a window, from the starting gains' state, for the state to forget
/// them (0.9 s: the position loop's time constant is 1/Kv ≈ 30–60 ms).
pub const WARMUP_SAMPLES: usize = 150;
/// Share of the starting gains' contour error the windows hold at least.
pub const ERROR_SHARE: f64 = 0.5;
/// Most samples of all windows together.
pub const MAX_WINDOW_SAMPLES: usize = 24_000;
/// Grid values the coarse scan of an axis visits, about.
pub const COARSE_POINTS: usize = 120;
/// Most coordinate-descent sweeps.
const MAX_SWEEPS: usize = 20;

/// One window: the samples `[start, end)` counted, simulated from `warm` on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Span {
    warm: usize,
    start: usize,
    end: usize,
}

/// The representative windows of a trajectory at the starting gains, in sample order, with the
/// drive states at their warm-up starts; and the mean |ε_C| of the whole run there, µm.
fn windows(
    machine: &Machine,
    start: &PerAxis<Gains>,
) -> (Vec<Span>, Vec<PerAxis<DriveState>>, f64) {
    let run = machine.simulate_constant(*start);
    let cutting = &machine.trajectory.cutting;
    let n = machine.trajectory.len();
    let mut chunks: Vec<(f64, usize)> = (0..n.div_ceil(WINDOW_SAMPLES))
        .map(|c| {
            let (a, b) = (c * WINDOW_SAMPLES, ((c + 1) * WINDOW_SAMPLES).min(n));
            let sum: f64 = (a..b)
                .filter(|&k| cutting[k])
                .map(|k| run.errors.eps_c[k].abs())
                .sum();
            (sum, c)
        })
        .filter(|(sum, _)| *sum > 0.0)
        .collect();
    let total: f64 = chunks.iter().map(|c| c.0).sum();
    let cut = cutting.iter().filter(|&&c| c).count().max(1);
    let whole_mean_um = 1000.0 * total / cut as f64;
    // Largest error first; ties by position, so the choice is deterministic.
    chunks.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
    let mut chosen = Vec::new();
    let (mut held, mut samples) = (0.0, 0);
    for (sum, c) in chunks {
        if held >= ERROR_SHARE * total || samples + WINDOW_SAMPLES > MAX_WINDOW_SAMPLES {
            break;
        }
        held += sum;
        samples += WINDOW_SAMPLES;
        chosen.push(c);
    }
    chosen.sort_unstable();
    let spans: Vec<Span> = chosen
        .into_iter()
        .map(|c| {
            let (a, b) = (c * WINDOW_SAMPLES, ((c + 1) * WINDOW_SAMPLES).min(n));
            Span {
                warm: a.saturating_sub(WARMUP_SAMPLES),
                start: a,
                end: b,
            }
        })
        .collect();
    // The drive states at the warm-up starts, stepping once through the trajectory.
    let mut states = Vec::with_capacity(spans.len());
    let mut drives = machine.initial_states();
    let mut k = 0;
    for span in &spans {
        while k < span.warm {
            k += 1;
            let q = machine.trajectory.setpoints[k];
            for axis in Axis::ALL {
                machine.drives[axis].step(&mut drives[axis], q[axis.index()], start[axis]);
            }
        }
        states.push(drives);
    }
    (spans, states, whole_mean_um)
}

/// The grid of one axis: KP values × KF values (one value for the gain the case holds).
struct AxisGrid {
    kp: Vec<f64>,
    kf: Vec<f64>,
}

impl AxisGrid {
    fn gains(&self, (i, j): (usize, usize)) -> Gains {
        Gains {
            kp: self.kp[i],
            kf: self.kf[j],
        }
    }

    /// The grid point nearest `g`.
    fn nearest(&self, g: Gains) -> (usize, usize) {
        let near = |values: &[f64], v: f64| {
            (0..values.len())
                .min_by(|&a, &b| (values[a] - v).abs().total_cmp(&(values[b] - v).abs()))
                .expect("grids are not empty")
        };
        (near(&self.kp, g.kp), near(&self.kf, g.kf))
    }
}

/// A grid point of one axis: KP index, KF index.
type Point = (usize, usize);
/// The positions of an axis over every window, by axis and grid point.
type Cache = BTreeMap<(Axis, Point), std::sync::Arc<Vec<f64>>>;

/// Responses of the axes over the windows, simulated for each grid value visited, kept.
struct Responses {
    spans: Vec<Span>,
    states: Vec<PerAxis<DriveState>>,
    cache: Mutex<Cache>,
}

impl Responses {
    /// Positions of `axis` with `gains` over every window, warm-up included, concatenated.
    fn simulate(&self, machine: &Machine, axis: Axis, gains: Gains) -> Vec<f64> {
        let drive = &machine.drives[axis];
        let setpoints = &machine.trajectory.setpoints;
        let mut out = Vec::new();
        for (span, states) in self.spans.iter().zip(&self.states) {
            let mut state = states[axis];
            out.push(state.prev_position);
            for q in &setpoints[span.warm + 1..span.end] {
                out.push(drive.step(&mut state, q[axis.index()], gains).position);
            }
        }
        out
    }

    /// Makes sure the responses of `points` exist, simulating the missing ones in parallel.
    fn ensure(
        &self,
        machine: &Machine,
        grids: &PerAxis<AxisGrid>,
        points: &[(Axis, (usize, usize))],
    ) {
        let missing: Vec<(Axis, (usize, usize))> = {
            let cache = self.cache.lock().expect("no panic holds the lock");
            let mut m: Vec<_> = points
                .iter()
                .filter(|p| !cache.contains_key(p))
                .copied()
                .collect();
            m.sort();
            m.dedup();
            m
        };
        let made: Vec<_> = missing
            .par_iter()
            .map(|&(axis, at)| {
                (
                    (axis, at),
                    std::sync::Arc::new(self.simulate(machine, axis, grids[axis].gains(at))),
                )
            })
            .collect();
        self.cache
            .lock()
            .expect("no panic holds the lock")
            .extend(made);
    }

    fn get(&self, axis: Axis, at: (usize, usize)) -> std::sync::Arc<Vec<f64>> {
        self.cache.lock().expect("no panic holds the lock")[&(axis, at)].clone()
    }

    /// Mean |ε_C| over the windows' cutting samples with `pick` on every axis, µm.
    fn mean_abs_um(
        &self,
        m: &Machine,
        pick: &PerAxis<(usize, usize)>,
        poses: &mut Vec<Pose>,
    ) -> f64 {
        let table = m.profile.table_height_mm;
        let positions = Axis::ALL.map(|a| self.get(a, pick[a]));
        let (mut sum, mut count) = (0.0, 0);
        let mut offset = 0;
        for span in &self.spans {
            let len = span.end - span.warm;
            poses.clear();
            poses.extend((offset..offset + len).map(|i| {
                let trig = RotaryTrig::new(positions[3][i], positions[4][i]);
                fkt(
                    table,
                    [positions[0][i], positions[1][i], positions[2][i]],
                    trig,
                )
            }));
            let (s, c) = contour_error_sum(
                &m.reference,
                &m.tool,
                m.window,
                poses,
                span.warm,
                span.start..span.end,
                &m.trajectory.cutting,
            );
            sum += s;
            count += c;
            offset += len;
        }
        if count == 0 {
            0.0
        } else {
            1000.0 * sum / count as f64
        }
    }
}

/// Where the coordinate descent over the tuned axes stopped, each axis searched coarse to fine.
struct Found {
    pick: PerAxis<(usize, usize)>,
    mean: f64,
    sweeps: usize,
    evaluations: usize,
    /// Axis responses it scored on, each counted once (simulated by it, or by an earlier
    /// descent sharing its responses).
    responses: usize,
}

fn descend(
    machine: &Machine,
    responses: &Responses,
    grids: &PerAxis<AxisGrid>,
    tuned: &[Axis],
    from: PerAxis<(usize, usize)>,
) -> Found {
    let mut current = from;
    let mut evaluations = 0;
    let used = Mutex::new(std::collections::BTreeSet::new());
    let score = |picks: &[PerAxis<(usize, usize)>], evaluations: &mut usize| -> Vec<f64> {
        let points: Vec<(Axis, (usize, usize))> = picks
            .iter()
            .flat_map(|p| Axis::ALL.map(|a| (a, p[a])))
            .collect();
        responses.ensure(machine, grids, &points);
        used.lock()
            .expect("no panic holds the lock")
            .extend(points.iter().copied());
        *evaluations += picks.len();
        picks
            .par_iter()
            .map_init(Vec::new, |poses, p| {
                responses.mean_abs_um(machine, p, poses)
            })
            .collect()
    };
    let mut mean = score(&[current], &mut evaluations)[0];
    let mut sweeps = 0;
    while sweeps < MAX_SWEEPS {
        sweeps += 1;
        let mut moved = false;
        for &axis in tuned {
            let g = &grids[axis];
            let (n_kp, n_kf) = (g.kp.len(), g.kf.len());
            // Coarse: every few values of each gain, the current point included.
            let ratio = (n_kf as f64 / n_kp as f64).sqrt();
            let across = (COARSE_POINTS as f64).sqrt();
            let step_kp = ((n_kp as f64 / (across / ratio).max(1.0)).ceil() as usize).max(1);
            let step_kf = ((n_kf as f64 / (across * ratio).max(1.0)).ceil() as usize).max(1);
            let mut picks: Vec<PerAxis<(usize, usize)>> = Vec::new();
            for i in (0..n_kp).step_by(step_kp) {
                for j in (0..n_kf).step_by(step_kf) {
                    let mut p = current;
                    p[axis] = (i, j);
                    picks.push(p);
                }
            }
            let scores = score(&picks, &mut evaluations);
            let mut best = (current[axis], mean);
            for (p, s) in picks.iter().zip(&scores) {
                if *s < best.1 || (*s == best.1 && p[axis] < best.0) {
                    best = (p[axis], *s);
                }
            }
            // Fine: a pattern search on the full grid, the step halving down to one value.
            let (mut dk, mut df) = (step_kp, step_kf);
            loop {
                let (i, j) = best.0;
                let mut around = Vec::new();
                for (di, dj) in [
                    (-1, 0),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (-1, 1),
                    (1, -1),
                    (1, 1),
                ] {
                    let ni = i as i64 + di * dk as i64;
                    let nj = j as i64 + dj * df as i64;
                    if (0..n_kp as i64).contains(&ni) && (0..n_kf as i64).contains(&nj) {
                        let mut p = current;
                        p[axis] = (ni as usize, nj as usize);
                        if p[axis] != best.0 {
                            around.push(p);
                        }
                    }
                }
                around.dedup();
                let scores = score(&around, &mut evaluations);
                let better = around
                    .iter()
                    .zip(&scores)
                    .filter(|(_, s)| **s < best.1)
                    .min_by(|a, b| a.1.total_cmp(b.1).then(a.0[axis].cmp(&b.0[axis])));
                match better {
                    Some((p, s)) => best = (p[axis], *s),
                    None if dk == 1 && df == 1 => break,
                    None => {
                        dk = dk.div_ceil(2);
                        df = df.div_ceil(2);
                    }
                }
            }
            if best.1 < mean {
                current[axis] = best.0;
                mean = best.1;
                moved = true;
            }
        }
        if !moved {
            break;
        }
    }
    let responses = used.into_inner().expect("no panic held the lock").len();
    Found {
        pick: current,
        mean,
        sweeps,
        evaluations,
        responses,
    }
}

/// The grid of every axis for `case`: the tuned axes' admissible grids, one point (`start`) for
/// the others.
fn grids(
    machine: &Machine,
    tuned: &[Axis],
    start: PerAxis<Gains>,
    case: Case,
) -> PerAxis<AxisGrid> {
    PerAxis::from_fn(|a| {
        let p = &machine.profile.axes[a];
        let s = start[a];
        let (kp, kf) = match case {
            _ if !tuned.contains(&a) => (vec![s.kp], vec![s.kf]),
            Case::Both => (
                super::grid(p.kp_range, KP_STEP),
                super::grid(p.kf_range, KF_STEP),
            ),
            Case::Kp => (super::grid(p.kp_range, KP_STEP), vec![s.kf]),
            Case::Kf => (vec![s.kp], super::grid(p.kf_range, KF_STEP)),
        };
        AxisGrid { kp, kf }
    })
}

/// The grid point check start `index` (1 ..= starts) descends from: seeded random values of
/// every tuned axis, drawn in start order from one seed, so each start is found without the
/// others.
fn check_start(grids: &PerAxis<AxisGrid>, tuned: &[Axis], index: usize) -> PerAxis<Point> {
    let mut seed = 0x0CA1_1B4A_7E00_0001_u64;
    let mut from = PerAxis::from_fn(|_| (0, 0));
    for _ in 0..index {
        for &axis in tuned {
            let g = &grids[axis];
            let mut draw = |n: usize| {
                let u = crate::robustness::uniform(&mut seed);
                ((u * n as f64) as usize).min(n - 1)
            };
            from[axis] = (draw(g.kp.len()), draw(g.kf.len()));
        }
    }
    from
}

/// The windows of a job's calibration: the same for each of its descents.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindowsSummary {
    /// Windows chosen.
    pub count: usize,
    /// Samples counted in them (warm-ups not counted).
    pub samples: usize,
    /// Samples of the whole trajectory.
    pub trajectory_samples: usize,
    /// Mean |ε_C| of the whole run at the starting gains, µm.
    pub start_mean_abs_um: f64,
}

/// One coordinate descent of the windowed method (module docs): from the starting gains
/// (`start` 0) or from the seeded grid point of check start `start` (1 ..= `starts`). Each is a
/// pure function of the job, so the descents of one calibration run apart, as the `calibrate`
/// tasks of several workers, or in turn sharing their responses ([`Descents`]);
/// [`join`] takes them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Descent {
    /// 0: from the starting gains; i ≥ 1: from the i-th seeded start of the check.
    pub start: usize,
    /// The calibrated axes, sorted; every descent of a job has the same.
    pub axes: Vec<Axis>,
    /// Where it stopped, every axis (the others as started).
    pub gains: PerAxis<Gains>,
    /// Mean |ε_C| over the windows' cutting samples at `gains`, µm.
    pub windows_mean_abs_um: f64,
    /// Coordinate-descent sweeps.
    pub sweeps: usize,
    /// Contour evaluations on the windows.
    pub evaluations: usize,
    /// Axis responses over the windows it scored on, each counted once: what it simulates
    /// when it runs alone (descents run together share their responses, so their cost is less).
    pub simulations: usize,
    pub windows: WindowsSummary,
}

/// One windowed calibration between its descents: the grids, the windows and every axis response
/// simulated on them so far (module docs). Its descents share the responses: a later one
/// simulates only what no earlier one did, and each ends where it would alone, since a response
/// is a pure function of its axis and grid point. What `oga-worker run` keeps for all of a job's
/// descents, and a worker between the calibrate tasks of one job. It holds about
/// 220 kB per response (at most [`MAX_WINDOW_SAMPLES`] samples and their warm-ups); the whole
/// impeller's three descents simulate about 2 000.
pub struct Descents {
    tuned: Vec<Axis>,
    start: PerAxis<Gains>,
    grids: PerAxis<AxisGrid>,
    responses: Responses,
    windows: WindowsSummary,
}

impl Descents {
    /// The calibration of `tuned` (sorted, without repeats) from `start` for `case` on
    /// `machine`: its windows chosen, no response simulated yet.
    pub(super) fn new(
        machine: &Machine,
        tuned: &[Axis],
        start: PerAxis<Gains>,
        case: Case,
    ) -> Self {
        let grids = grids(machine, tuned, start, case);
        let (spans, states, start_mean_um) = windows(machine, &start);
        let windows = WindowsSummary {
            count: spans.len(),
            samples: spans.iter().map(|s| s.end - s.start).sum(),
            trajectory_samples: machine.trajectory.len(),
            start_mean_abs_um: start_mean_um,
        };
        Descents {
            tuned: tuned.to_vec(),
            start,
            grids,
            responses: Responses {
                spans,
                states,
                cache: Mutex::new(BTreeMap::new()),
            },
            windows,
        }
    }

    /// Descent `index` (0: from the starting gains; i ≥ 1: the i-th seeded start) on `machine`,
    /// the machine this calibration was made for.
    pub fn descent(&self, machine: &Machine, index: usize) -> Descent {
        let from = match index {
            0 => PerAxis::from_fn(|a| self.grids[a].nearest(self.start[a])),
            i => check_start(&self.grids, &self.tuned, i),
        };
        let found = descend(machine, &self.responses, &self.grids, &self.tuned, from);
        Descent {
            start: index,
            axes: self.tuned.clone(),
            gains: PerAxis::from_fn(|a| self.grids[a].gains(found.pick[a])),
            windows_mean_abs_um: found.mean,
            sweeps: found.sweeps,
            evaluations: found.evaluations,
            simulations: found.responses,
            windows: self.windows,
        }
    }

    /// Axis responses simulated so far, by every descent together.
    pub fn simulated(&self) -> usize {
        self.responses
            .cache
            .lock()
            .expect("no panic holds the lock")
            .len()
    }
}

/// The descent `K*` is taken from: the one from the starting gains unless a check start ends
/// strictly lower on the windows (the first such, in start order). `None` for no descents.
pub fn best(descents: &[Descent]) -> Option<&Descent> {
    let (first, checks) = descents.split_first()?;
    Some(checks.iter().fold(first, |best, d| {
        if d.windows_mean_abs_um < best.windows_mean_abs_um {
            d
        } else {
            best
        }
    }))
}

/// `K*` from the descents of one calibration, in start order (0, 1, …), checked on the whole
/// trajectory: the figure the report and the search start from.
pub(super) fn join(machine: &Machine, descents: &[Descent]) -> Calibration {
    let main = &descents[0];
    let chosen = best(descents).expect("a calibration has its first descent");
    let checks = &descents[1..];
    let check_evaluations: usize = checks.iter().map(|d| d.evaluations).sum();
    let best_of_check = checks
        .iter()
        .map(|d| d.windows_mean_abs_um)
        .fold(f64::INFINITY, f64::min);
    let whole = machine.simulate_constant(chosen.gains);
    let whole_mean_um = whole
        .contour_summary(&machine.trajectory.cutting)
        .mean_abs_um;
    let w = main.windows;
    Calibration {
        gains: chosen.gains,
        method: format!(
            "{} windows of {WINDOW_SAMPLES} samples ({} of {}, the largest share of the \
             contour error at the starting gains, {:.0} % held at most), each from the starting \
             gains' state {WARMUP_SAMPLES} samples before; each axis's grid (KP step {KP_STEP}, KF \
             step {KF_STEP}) scanned on about {COARSE_POINTS} values, then a pattern search on the \
             full grid; coordinate descent over the tuned axes until no axis moves, {} descents \
             (from the starting gains and each seeded start); on the whole trajectory: {:.4} µm at the starting gains, {:.4} µm \
             at K* ({:.4} µm on the windows)",
            w.count,
            w.samples,
            w.trajectory_samples,
            100.0 * ERROR_SHARE,
            descents.len(),
            w.start_mean_abs_um,
            whole_mean_um,
            chosen.windows_mean_abs_um
        ),
        sweeps: main.sweeps,
        simulations: descents.iter().map(|d| d.simulations).sum(),
        evaluations: main.evaluations + check_evaluations,
        mean_abs_um: whole_mean_um,
        check: (!checks.is_empty()).then(|| CalibrationCheck {
            method: format!(
                "multi-start ({} seeded starts, on the windows)",
                checks.len()
            ),
            evaluations: check_evaluations,
            descent_mean_abs_um: main.windows_mean_abs_um,
            best_mean_abs_um: best_of_check.min(main.windows_mean_abs_um),
            gap_um: (main.windows_mean_abs_um - best_of_check).max(0.0),
        }),
    }
}

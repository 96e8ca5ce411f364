//! A recorded servo trace, as `identify` and `simulate --replay` read it (CSV with a header).
//!
//! Columns, by header name (case-insensitive, any order, other columns ignored):
//! - time: `t_s` (seconds) or `t_ms` (milliseconds), strictly increasing at a constant period
//!   that divides the profile's IPO period `Ts` (1 ms, 2 ms, 3 ms, 6 ms for 6 ms);
//! - per axis `a` (x, y, z, a, c): the setpoint `a_set_UNIT`, the measured position
//!   `a_pos_UNIT` (or `a_act_`, `a_fb_`, `a_sim_`), optionally the motor current `a_current_a`
//!   in A and the active gains `a_kp`, `a_kf`;
//! - units: `mm`, `um`, `m`, `in` on linear axes, `rad`, `deg` on rotary ones.
//!
//! Rows are kept every `Ts`, starting with the first. `oga-worker simulate --trace` writes this
//! format, so a simulated trace reads back.

use crate::WorkerError;
use oga_engine::axis::Gains;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::identify::AxisRecord;
use std::f64::consts::PI;
use std::path::Path;

/// Names a measured position may go by after the axis.
const POSITION_NAMES: [&str; 4] = ["pos", "act", "fb", "sim"];

/// Range of the least-squares ratio of measured position to setpoint (about their means) that
/// a trace in consistent units has; a tracking lag keeps it near 1, a unit mistake makes it
/// 1000, 25.4 or 57.3.
const UNIT_RATIO_BOUNDS: (f64, f64) = (0.67, 1.5);

/// Smallest setpoint range, mm or rad, over which the unit check means anything.
const UNIT_CHECK_MIN_STROKE: f64 = 1e-3;

/// Largest relative deviation of one time step from the trace's period.
const PERIOD_TOLERANCE: f64 = 0.01;

/// A trace read and checked, at its own sample period.
#[derive(Debug)]
pub struct Recording {
    path: String,
    /// Sample period of the file, s.
    pub period_s: f64,
    /// File rows per IPO sample.
    pub decimation: usize,
    /// Per axis: which columns it has.
    columns: PerAxis<Option<AxisColumns>>,
    values: Vec<Vec<f64>>,
}

#[derive(Clone, Debug)]
struct AxisColumns {
    set: (usize, f64),
    position: (usize, f64),
    current: Option<usize>,
    kp: Option<usize>,
    kf: Option<usize>,
}

impl Recording {
    /// Reads `path` for a profile whose IPO period is `ts` seconds.
    pub fn read(path: &Path, ts: f64) -> Result<Self, WorkerError> {
        let name = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|e| WorkerError::File {
            path: name.clone(),
            message: e.to_string(),
        })?;
        Self::from_reader(&name, file, ts)
    }

    /// Reads a trace from `reader`; `path` names it in errors.
    pub fn from_reader(
        path: &str,
        reader: impl std::io::Read,
        ts: f64,
    ) -> Result<Self, WorkerError> {
        let bad = |message: String| WorkerError::File {
            path: path.to_string(),
            message,
        };
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(reader);
        let header: Vec<String> = csv
            .headers()
            .map_err(|e| bad(e.to_string()))?
            .iter()
            .map(|h| h.trim_start_matches('\u{feff}').to_ascii_lowercase())
            .collect();
        let find = |n: &str| header.iter().position(|h| h == n);
        let (time, time_scale) = match (find("t_s"), find("t_ms")) {
            (Some(i), _) => (i, 1.0),
            (None, Some(i)) => (i, 1e-3),
            (None, None) => {
                return Err(bad(format!(
                    "no time column: name it `t_s` or `t_ms` (columns: {})",
                    header.join(", ")
                )))
            }
        };
        let mut columns = PerAxis::from_fn(|_| None);
        for axis in Axis::ALL {
            columns[axis] = axis_columns(axis, &header).map_err(&bad)?;
        }
        let used: Vec<usize> = std::iter::once(time)
            .chain(columns.iter().flat_map(|(_, c)| {
                c.iter().flat_map(|c: &AxisColumns| {
                    [Some(c.set.0), Some(c.position.0), c.current, c.kp, c.kf]
                        .into_iter()
                        .flatten()
                })
            }))
            .collect();
        if used.len() == 1 {
            return Err(bad(format!(
                "no axis has both a setpoint and a position column (e.g. `y_set_mm`, `y_pos_mm`); \
                 columns: {}",
                header.join(", ")
            )));
        }
        let mut values = vec![Vec::new(); header.len()];
        let mut lines = Vec::new();
        for record in csv.records() {
            let record = record.map_err(|e| bad(e.to_string()))?;
            let line = record.position().map_or(0, |p| p.line());
            for &i in &used {
                let field = record.get(i).unwrap_or("");
                let v: f64 = field.parse().map_err(|_| {
                    bad(format!(
                        "line {line}, column `{}`: `{field}` is not a number",
                        header[i]
                    ))
                })?;
                if !v.is_finite() {
                    return Err(bad(format!(
                        "line {line}, column `{}`: `{field}` is not a finite number",
                        header[i]
                    )));
                }
                values[i].push(v);
            }
            lines.push(line);
        }
        let t: Vec<f64> = values[time].iter().map(|v| v * time_scale).collect();
        if t.len() < 2 {
            return Err(bad(format!("{} rows: a trace needs many samples", t.len())));
        }
        let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        for (k, &dt) in steps.iter().enumerate() {
            if dt <= 0.0 {
                return Err(bad(format!(
                    "line {}, column `{}`: time does not increase ({} after {})",
                    lines[k + 1],
                    header[time],
                    values[time][k + 1],
                    values[time][k]
                )));
            }
        }
        steps.sort_by(f64::total_cmp);
        let period_s = steps[steps.len() / 2];
        for (k, w) in t.windows(2).enumerate() {
            let dt = w[1] - w[0];
            if (dt - period_s).abs() > PERIOD_TOLERANCE * period_s {
                return Err(bad(format!(
                    "line {}, column `{}`: a time step of {dt:.6} s in a trace sampled every \
                     {period_s:.6} s (a gap, or lost samples)",
                    lines[k + 1],
                    header[time]
                )));
            }
        }
        let ratio = ts / period_s;
        let decimation = ratio.round();
        if decimation < 1.0 || (ratio - decimation).abs() > 1e-3 * ratio {
            return Err(bad(format!(
                "the trace is sampled every {period_s:.6} s, which does not divide the profile's \
                 IPO period {ts} s; record at the servo period (e.g. 1 ms) or at {ts} s"
            )));
        }
        Ok(Recording {
            path: path.to_string(),
            period_s,
            decimation: decimation as usize,
            columns,
            values,
        })
    }

    /// Axes with a setpoint and a position column.
    pub fn axes(&self) -> Vec<Axis> {
        Axis::ALL
            .into_iter()
            .filter(|&a| self.columns[a].is_some())
            .collect()
    }

    /// True when `axis` has a current column.
    pub fn has_current(&self, axis: Axis) -> bool {
        self.columns[axis]
            .as_ref()
            .is_some_and(|c| c.current.is_some())
    }

    /// The samples of `axis` every `Ts`, in mm or rad, with the gains of its `kp`/`kf` columns
    /// or `gains` where it has none.
    pub fn record(&self, axis: Axis, gains: Gains) -> Result<AxisRecord, WorkerError> {
        let c = self.columns[axis]
            .as_ref()
            .ok_or_else(|| WorkerError::File {
                path: self.path.clone(),
                message: format!(
                    "no columns for axis {axis}: it needs `{0}_set_UNIT` and `{0}_pos_UNIT`",
                    axis.name()
                ),
            })?;
        let step = self.decimation;
        let column = |(i, scale): (usize, f64)| -> Vec<f64> {
            self.values[i]
                .iter()
                .step_by(step)
                .map(|v| v * scale)
                .collect()
        };
        let setpoints = column(c.set);
        let positions = column(c.position);
        let n = setpoints.len();
        let gain = |i: Option<usize>, fallback: f64| match i {
            Some(i) => column((i, 1.0)),
            None => vec![fallback; n],
        };
        let (kp, kf) = (gain(c.kp, gains.kp), gain(c.kf, gains.kf));
        let record = AxisRecord {
            currents: c.current.map(|i| column((i, 1.0))),
            gains: kp
                .iter()
                .zip(&kf)
                .map(|(&kp, &kf)| Gains { kp, kf })
                .collect(),
            setpoints,
            positions,
        };
        self.check_units(axis, c, &record)?;
        Ok(record)
    }

    /// A position column in another unit than its setpoint column moves k× as far: refuse it.
    fn check_units(&self, axis: Axis, c: &AxisColumns, r: &AxisRecord) -> Result<(), WorkerError> {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let (ms, mp) = (mean(&r.setpoints), mean(&r.positions));
        let (mut sp, mut ss) = (0.0, 0.0);
        for (s, p) in r.setpoints.iter().zip(&r.positions) {
            sp += (s - ms) * (p - mp);
            ss += (s - ms) * (s - ms);
        }
        let (lo, hi) = r
            .setpoints
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        if hi - lo < UNIT_CHECK_MIN_STROKE {
            return Ok(());
        }
        let k = sp / ss;
        if !(UNIT_RATIO_BOUNDS.0..=UNIT_RATIO_BOUNDS.1).contains(&k) {
            let set = self.header_name(axis, "set", c.set.1);
            return Err(WorkerError::File {
                path: self.path.clone(),
                message: format!(
                    "the measured position of axis {axis} moves {k:.4}× as far as `{set}`: is \
                     each column in the unit its name states?"
                ),
            });
        }
        Ok(())
    }

    fn header_name(&self, axis: Axis, what: &str, scale: f64) -> String {
        let unit = units(axis)
            .iter()
            .find(|(_, s)| *s == scale)
            .map_or("?", |(u, _)| u);
        format!("{}_{what}_{unit}", axis.name())
    }
}

/// The units an axis's positions may be given in, with their factor to mm or rad.
fn units(axis: Axis) -> &'static [(&'static str, f64)] {
    if axis.is_rotary() {
        &[("rad", 1.0), ("deg", PI / 180.0)]
    } else {
        &[("mm", 1.0), ("um", 1e-3), ("m", 1e3), ("in", 25.4)]
    }
}

/// The columns of `axis` in `header`; `None` when it has neither setpoint nor position.
fn axis_columns(axis: Axis, header: &[String]) -> Result<Option<AxisColumns>, String> {
    let prefix = |what: &str| format!("{}_{what}_", axis.name());
    let with_unit = |what: &str| -> Result<Option<(usize, f64)>, String> {
        let p = prefix(what);
        let Some(i) = header.iter().position(|h| h.starts_with(&p)) else {
            return Ok(None);
        };
        let unit = &header[i][p.len()..];
        match units(axis).iter().find(|(u, _)| *u == unit) {
            Some(&(_, scale)) => Ok(Some((i, scale))),
            None => Err(format!(
                "column `{}`: unknown unit `{unit}` for axis {axis}; use {}",
                header[i],
                units(axis)
                    .iter()
                    .map(|(u, _)| *u)
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
        }
    };
    let set = with_unit("set")?;
    let mut position = None;
    for name in POSITION_NAMES {
        if let Some(p) = with_unit(name)? {
            position = Some(p);
            break;
        }
    }
    let exact = |n: String| header.iter().position(|h| *h == n);
    let current_name = format!("{}_current_a", axis.name());
    if let Some(i) = header
        .iter()
        .position(|h| h.starts_with(&prefix("current")))
    {
        if header[i] != current_name {
            return Err(format!(
                "column `{}`: a current is given in A, as `{current_name}`",
                header[i]
            ));
        }
    }
    match (set, position) {
        (None, None) => Ok(None),
        (Some(set), Some(position)) => Ok(Some(AxisColumns {
            set,
            position,
            current: exact(current_name),
            kp: exact(format!("{}_kp", axis.name())),
            kf: exact(format!("{}_kf", axis.name())),
        })),
        (Some(_), None) => Err(format!(
            "axis {axis} has a setpoint column but no measured position (`{}UNIT`)",
            prefix("pos")
        )),
        (None, Some(_)) => Err(format!(
            "axis {axis} has a position column but no setpoint (`{}UNIT`)",
            prefix("set")
        )),
    }
}

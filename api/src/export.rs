//! Schedule exports a controller can use, and their readers (every export round-trips).
//!
//! - CSV: [`ScheduleDoc::to_csv`] / [`ScheduleDoc::from_csv`].
//! - JSON: the [`ScheduleDoc`] itself (serde).
//! - LinuxCNC: a `halstreamer` data file ([`halstreamer`]) and the matching HAL snippet
//!   ([`hal_snippet`]): one `streamer` float pin per exported gain, `net` to `pid.N.Pgain` and
//!   `pid.N.FF1` of the joint each axis drives. The file is resampled from `Ts` to the servo
//!   period: the gains of IPO sample `k` act during the interval `((k−1)·Ts, k·Ts]` (the
//!   engine's convention), so servo tick `i`, at `i·T_servo` from the start, plays sample
//!   `⌊i·T_servo/Ts⌋ + 1`, held. `Pgain = KP·1000/60` in 1/s, `FF1 = KF`.
//!
//! The stream is indexed by time, not by path position: it stays in step with the motion only
//! when the program runs at 100 % feed override, with no feed hold, from its first sample.

use crate::wire::{ScheduleDoc, ScheduleRow};
use oga_engine::axis::Axis;
use oga_engine::error::FieldError;

/// Which LinuxCNC joint each exported axis drives (its `pid.N`).
#[derive(Clone, Debug, PartialEq)]
pub struct JointMap(pub Vec<(Axis, u32)>);

impl JointMap {
    /// Parses `y=1,z=2,a=3` (axis `=` joint, comma separated; `:` works as well as `=`).
    pub fn parse(text: &str) -> Result<JointMap, FieldError> {
        let err = |m: String| FieldError::new("joints", m);
        let mut map = Vec::new();
        for pair in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (axis, joint) = pair
                .split_once(['=', ':'])
                .ok_or_else(|| err(format!("`{pair}` is not axis=joint, e.g. y=1")))?;
            let axis = Axis::ALL
                .into_iter()
                .find(|a| a.name().eq_ignore_ascii_case(axis.trim()))
                .ok_or_else(|| err(format!("`{axis}` is not an axis (x y z a c)")))?;
            let joint: u32 = joint
                .trim()
                .parse()
                .ok()
                .filter(|&j| j < 16)
                .ok_or_else(|| err(format!("joint `{joint}` of {axis} is not 0 … 15")))?;
            if map.iter().any(|&(a, j)| a == axis || j == joint) {
                return Err(err(format!("`{pair}` repeats an axis or a joint")));
            }
            map.push((axis, joint));
        }
        if map.is_empty() {
            return Err(err("names no axis; e.g. y=1,z=2,a=3".into()));
        }
        Ok(JointMap(map))
    }

    /// Joints 0 … 4 for X Y Z A C, as LinuxCNC's `trivkins coordinates=XYZAC` numbers them.
    pub fn identity() -> JointMap {
        JointMap(Axis::ALL.iter().map(|&a| (a, a.index() as u32)).collect())
    }
}

/// Shortest servo period exported, s (a 10 kHz servo thread; LinuxCNC's default is 1 kHz).
pub const MIN_SERVO_PERIOD_S: f64 = 1e-4;
/// Most lines of a `halstreamer` file (33 minutes at 1 kHz).
pub const MAX_STREAM_TICKS: usize = 2_000_000;

/// Checks a servo period, s: finite, [`MIN_SERVO_PERIOD_S`] … `Ts`.
pub fn check_servo_period(servo_period_s: f64, ipo_period_s: f64) -> Result<(), FieldError> {
    if servo_period_s.is_finite() && (MIN_SERVO_PERIOD_S..=ipo_period_s).contains(&servo_period_s) {
        Ok(())
    } else {
        Err(FieldError::new(
            "servo_period_s",
            format!(
                "must lie in {MIN_SERVO_PERIOD_S} … {ipo_period_s} s (the IPO period), got {servo_period_s}"
            ),
        ))
    }
}

/// Checks the servo period and that the stream fits [`MAX_STREAM_TICKS`] lines; returns the
/// number of ticks.
fn checked_ticks(doc: &ScheduleDoc, servo_period_s: f64) -> Result<usize, FieldError> {
    check_servo_period(servo_period_s, doc.ipo_period_s)?;
    let ticks = servo_ticks(doc, servo_period_s);
    if ticks > MAX_STREAM_TICKS {
        return Err(FieldError::new(
            "servo_period_s",
            format!(
                "the stream would have {ticks} lines, more than {MAX_STREAM_TICKS}; choose a longer servo period"
            ),
        ));
    }
    Ok(ticks)
}

/// Number of servo ticks the stream has: the schedule's duration `(rows − 1)·Ts` over the servo
/// period.
pub fn servo_ticks(doc: &ScheduleDoc, servo_period_s: f64) -> usize {
    let duration = doc.rows.len().saturating_sub(1) as f64 * doc.ipo_period_s;
    (duration / servo_period_s).round() as usize
}

/// The IPO sample servo tick `i` plays.
fn sample_of_tick(i: usize, servo_period_s: f64, doc: &ScheduleDoc) -> usize {
    // A small tolerance keeps exact multiples (Ts = 6·T_servo) on their own sample.
    let k = (i as f64 * servo_period_s / doc.ipo_period_s + 1e-9).floor() as usize + 1;
    k.min(doc.rows.len() - 1)
}

fn column(doc: &ScheduleDoc, axis: Axis) -> Result<usize, FieldError> {
    doc.axes.iter().position(|&a| a == axis).ok_or_else(|| {
        FieldError::new(
            "joints",
            format!("the schedule has no axis {}", axis.name()),
        )
    })
}

const KV_PER_KP: f64 = 1000.0 / 60.0;

/// The `halstreamer` data file: header comments (units, sampling, pin order), then one line per
/// servo tick with `Pgain FF1` of each mapped axis in map order.
pub fn halstreamer(
    doc: &ScheduleDoc,
    servo_period_s: f64,
    map: &JointMap,
) -> Result<String, FieldError> {
    Ok(halstreamer_chunks(doc, servo_period_s, map, usize::MAX)?.collect())
}

/// [`halstreamer`] as text chunks of about `lines_per_chunk` lines each (the header first), so a
/// server can stream a long file without holding it.
pub fn halstreamer_chunks<'a>(
    doc: &'a ScheduleDoc,
    servo_period_s: f64,
    map: &JointMap,
    lines_per_chunk: usize,
) -> Result<impl Iterator<Item = String> + 'a, FieldError> {
    let ticks = checked_ticks(doc, servo_period_s)?;
    let columns = map
        .0
        .iter()
        .map(|&(a, _)| column(doc, a))
        .collect::<Result<Vec<_>, _>>()?;
    let header = format!(
        "# OGA gain schedule for LinuxCNC halstreamer: one line per servo period of {servo_period_s} s \
         ({ticks} lines), resampled from Ts = {} s (gains held between IPO samples)\n\
         # columns: {}\n\
         # Pgain in 1/s (= KP·1000/60, KP in {}), FF1 dimensionless (= KF)\n",
        doc.ipo_period_s,
        map.0
            .iter()
            .map(|(a, j)| format!("{a}:Pgain(pid.{j}) {a}:FF1(pid.{j})", a = a.name()))
            .collect::<Vec<_>>()
            .join(" "),
        doc.kp_unit,
    );
    let per = lines_per_chunk.max(1);
    let bodies = (0..ticks.div_ceil(per)).map(move |c| {
        let mut out = String::new();
        for i in c * per..((c + 1) * per).min(ticks) {
            let row = &doc.rows[sample_of_tick(i, servo_period_s, doc)];
            for (n, &col) in columns.iter().enumerate() {
                let [kp, kf] = row.gains[col];
                if n > 0 {
                    out.push(' ');
                }
                out.push_str(&format!("{} {kf}", kp * KV_PER_KP));
            }
            out.push('\n');
        }
        out
    });
    Ok(std::iter::once(header).chain(bodies))
}

/// The HAL snippet that plays `file_name` through a `streamer` into the PID gains.
pub fn hal_snippet(
    doc: &ScheduleDoc,
    servo_period_s: f64,
    map: &JointMap,
    file_name: &str,
) -> Result<String, FieldError> {
    let ticks = checked_ticks(doc, servo_period_s)?;
    for &(a, _) in &map.0 {
        column(doc, a)?;
    }
    // Two seconds of stream in the FIFO, or the whole file when shorter.
    let depth = ticks.clamp(1, ((2.0 / servo_period_s) as usize).max(1));
    let cfg = "f".repeat(2 * map.0.len());
    let mut out = format!(
        "# OGA gain schedule: plays {file_name} ({ticks} lines, one per servo period of \
         {servo_period_s} s) into the position-loop gains.\n\
         # Pgain in 1/s (= KP·1000/60), FF1 = KF. Remove any setp of these pins from your HAL files.\n\
         # Time-indexed: keep the feed override at 100 % and start the stream with the program:\n\
         #   halcmd setp streamer.0.enable 1 ; halstreamer {file_name}\n\
         loadrt streamer depth={depth} cfg={cfg}\n\
         addf streamer.0 servo-thread\n"
    );
    for (n, (a, j)) in map.0.iter().enumerate() {
        let a = a.name();
        out.push_str(&format!(
            "net oga-{a}-pgain streamer.0.pin.{} => pid.{j}.Pgain\n\
             net oga-{a}-ff1 streamer.0.pin.{} => pid.{j}.FF1\n",
            2 * n,
            2 * n + 1
        ));
    }
    Ok(out)
}

/// Reads a `halstreamer` file back into a schedule of the mapped axes at `Ts`: sample `k ≥ 1`
/// from the first servo tick of its interval; sample 0, the start at rest, which no interval
/// plays, takes sample 1's gains. Times and arc lengths are not in the file and come from
/// `template`.
pub fn read_halstreamer(
    text: &str,
    servo_period_s: f64,
    map: &JointMap,
    template: &ScheduleDoc,
) -> Result<ScheduleDoc, String> {
    let ticks: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .enumerate()
        .map(|(i, l)| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse::<f64>().map_err(|e| format!("tick {i}: {e}")))
                .collect::<Result<_, _>>()?;
            if v.len() == 2 * map.0.len() {
                Ok(v)
            } else {
                Err(format!(
                    "tick {i}: {} values, expected {}",
                    v.len(),
                    2 * map.0.len()
                ))
            }
        })
        .collect::<Result<_, _>>()?;
    if ticks.len() != servo_ticks(template, servo_period_s) {
        return Err(format!(
            "{} ticks, expected {}",
            ticks.len(),
            servo_ticks(template, servo_period_s)
        ));
    }
    let gains_at = |k: usize| -> Vec<[f64; 2]> {
        let i = ((k.max(1) - 1) as f64 * template.ipo_period_s / servo_period_s - 1e-9).ceil();
        let t = &ticks[(i.max(0.0) as usize).min(ticks.len() - 1)];
        (0..map.0.len())
            .map(|n| [t[2 * n] / KV_PER_KP, t[2 * n + 1]])
            .collect()
    };
    Ok(ScheduleDoc {
        ipo_period_s: template.ipo_period_s,
        axes: map.0.iter().map(|&(a, _)| a).collect(),
        kp_unit: template.kp_unit.clone(),
        rows: template
            .rows
            .iter()
            .enumerate()
            .map(|(k, r)| ScheduleRow {
                t_s: r.t_s,
                s_mm: r.s_mm,
                gains: gains_at(k),
            })
            .collect(),
    })
}

impl ScheduleDoc {
    /// Reads the CSV of [`ScheduleDoc::to_csv`] back.
    pub fn from_csv(text: &str) -> Result<ScheduleDoc, String> {
        let mut lines = text.lines();
        let comment = lines.next().ok_or("empty file")?;
        let ts: f64 = comment
            .split("Ts = ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .ok_or("the first line does not give `Ts = … s`")?;
        let kp_unit = comment
            .split("KP in ")
            .nth(1)
            .and_then(|r| r.strip_suffix(", KF dimensionless"))
            .ok_or("the first line does not give the KP unit")?
            .to_string();
        let header = lines.next().ok_or("no header line")?;
        let axes = header
            .split(',')
            .skip(2)
            .step_by(2)
            .map(|h| {
                let name = h.strip_prefix("KP_").ok_or(format!("bad column `{h}`"))?;
                Axis::ALL
                    .into_iter()
                    .find(|a| a.name().eq_ignore_ascii_case(name))
                    .ok_or(format!("unknown axis `{name}`"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let rows = lines
            .enumerate()
            .map(|(i, l)| {
                let v: Vec<f64> = l
                    .split(',')
                    .map(|x| x.parse::<f64>().map_err(|e| format!("row {i}: {e}")))
                    .collect::<Result<_, _>>()?;
                if v.len() != 2 + 2 * axes.len() {
                    return Err(format!("row {i}: {} values", v.len()));
                }
                Ok(ScheduleRow {
                    t_s: v[0],
                    s_mm: v[1],
                    gains: v[2..].chunks(2).map(|g| [g[0], g[1]]).collect(),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(ScheduleDoc {
            ipo_period_s: ts,
            axes,
            kp_unit,
            rows,
        })
    }
}

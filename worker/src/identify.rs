//! `identify`, `simulate --replay`, `profile merge` and `example excitation`: a machine profile
//! from a recorded servo trace, and the check that it reproduces the trace.

use crate::recording::Recording;
use crate::WorkerError;
use oga_api::identification::{AxisIdentification, Identification};
use oga_engine::axis::Gains;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::drive::DriveSample;
use oga_engine::identify::{self, AxisFit, AxisRecord, IdentifyOptions, Residuals};
use oga_engine::profile::MachineProfile;
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// Parses `y=1.2/0.9,z=1.8/0.8` (KP/KF per axis) over `defaults`.
pub fn parse_gains(text: &str, defaults: PerAxis<Gains>) -> Result<PerAxis<Gains>, WorkerError> {
    let mut gains = defaults;
    let bad = |message: String| WorkerError::File {
        path: "--gains".into(),
        message,
    };
    for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (axis, pair) = item
            .split_once('=')
            .ok_or_else(|| bad(format!("`{item}`: write AXIS=KP/KF, e.g. y=1.2/0.9")))?;
        let axis = Axis::parse(axis.trim())
            .ok_or_else(|| bad(format!("`{axis}`: unknown axis; use x, y, z, a or c")))?;
        let (kp, kf) = pair
            .split_once('/')
            .ok_or_else(|| bad(format!("`{item}`: write AXIS=KP/KF, e.g. y=1.2/0.9")))?;
        let number = |s: &str| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("`{item}`: `{s}` is not a finite number")))
        };
        gains[axis] = Gains {
            kp: number(kp)?,
            kf: number(kf)?,
        };
    }
    Ok(gains)
}

/// One axis fitted: its record at `Ts` and the fit.
pub struct FittedAxis {
    pub record: AxisRecord,
    pub fit: AxisFit,
}

/// Fits each of `axes` in `recording` on `base`, with `gains` where the trace has no gain
/// columns.
pub fn identify_axes(
    recording: &Recording,
    trace_name: &str,
    base: &MachineProfile,
    axes: &[Axis],
    gains: &PerAxis<Gains>,
    options: IdentifyOptions,
) -> Result<(Identification, Vec<FittedAxis>), WorkerError> {
    let mut document = Identification {
        base: base.name.clone(),
        trace: trace_name.to_string(),
        axes: Default::default(),
    };
    let mut fitted = Vec::new();
    for &axis in axes {
        let record = recording.record(axis, gains[axis])?;
        let fit =
            identify::identify(base, axis, &record, options).map_err(|e| WorkerError::File {
                path: trace_name.to_string(),
                message: format!("axis {axis}: {e}"),
            })?;
        document.axes.insert(
            axis.name().to_string(),
            AxisIdentification::of(&fit, record.len()),
        );
        fitted.push(FittedAxis { record, fit });
    }
    Ok((document, fitted))
}

/// The human summary of a fit, for stderr.
pub fn summary(document: &Identification) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "trace {} on base profile {}",
        document.trace, document.base
    );
    for (axis, fit) in &document.axes {
        let _ = writeln!(
            s,
            "axis {}: {} samples, {} iterations from the {}",
            axis.to_uppercase(),
            fit.samples,
            fit.iterations,
            fit.start
        );
        for e in &fit.estimates {
            let interval = match (e.ci95, e.std_error) {
                (Some([lo, hi]), Some(sigma)) if e.value.abs() > 10.0 * sigma => format!(
                    "±{:.3} % (95 % [{lo:.6e}, {hi:.6e}])",
                    100.0 * 1.96 * sigma / e.value.abs()
                ),
                (Some([lo, hi]), Some(sigma)) => {
                    format!("±{:.3e} (95 % [{lo:.6e}, {hi:.6e}])", 1.96 * sigma)
                }
                _ => "not determined".to_string(),
            };
            let _ = writeln!(
                s,
                "  {:<24} {:>13.6e}  (start {:>13.6e})  {interval}",
                e.parameter.field(),
                e.value,
                e.initial
            );
        }
        let _ = writeln!(s, "  {}", residual_line(axis, &fit.residuals));
        for w in &fit.warnings {
            let _ = writeln!(s, "  warning: {w}");
        }
    }
    s
}

/// `rms residual … of tracking error …; current …` in µm (linear) or mrad (rotary).
pub fn residual_line(axis: &str, r: &Residuals) -> String {
    let unit = if Axis::parse(axis).is_some_and(Axis::is_rotary) {
        "mrad"
    } else {
        "µm"
    };
    let mut s = format!(
        "rms position residual {:.4} {unit} (rms tracking error {:.4} {unit})",
        1000.0 * r.rms_position,
        1000.0 * r.rms_tracking_error
    );
    if let (Some(c), Some(m)) = (r.rms_current_a, r.rms_measured_current_a) {
        let _ = write!(s, "; rms current residual {c:.4} A (rms current {m:.4} A)");
    }
    s
}

/// Writes the measured-vs-fitted overlay of every fitted axis into `dir`.
pub fn write_plots(dir: &Path, ts: f64, fitted: &[FittedAxis]) -> Result<(), WorkerError> {
    std::fs::create_dir_all(dir)?;
    for f in fitted {
        let simulated: Vec<f64> = f.fit.replay.iter().map(|s| s.position).collect();
        let current: Vec<f64> = f.fit.replay.iter().map(|s| s.current).collect();
        let plot = oga_plots::replay(&oga_plots::Replay {
            axis: f.fit.axis.name(),
            rotary: f.fit.axis.is_rotary(),
            ipo_period_s: ts,
            setpoints: &f.record.setpoints,
            measured: &f.record.positions,
            simulated: &simulated,
            measured_current: f.record.currents.as_deref(),
            simulated_current: &current,
        })
        .map_err(|message| WorkerError::File {
            path: dir.display().to_string(),
            message,
        })?;
        std::fs::write(dir.join(format!("{}.svg", plot.name)), plot.svg)?;
    }
    Ok(())
}

/// One axis replayed on a profile.
pub struct Replayed {
    pub axis: Axis,
    pub record: AxisRecord,
    pub samples: Vec<DriveSample>,
    pub residuals: Residuals,
}

/// Replays every axis of `recording` on `profile` (`simulate --replay`).
pub fn replay(
    recording: &Recording,
    profile: &MachineProfile,
    gains: &PerAxis<Gains>,
) -> Result<Vec<Replayed>, WorkerError> {
    recording
        .axes()
        .into_iter()
        .map(|axis| {
            let record = recording.record(axis, gains[axis])?;
            let samples = identify::replay(profile, axis, &record);
            let residuals = identify::residuals(&record, &samples);
            Ok(Replayed {
                axis,
                record,
                samples,
                residuals,
            })
        })
        .collect()
}

/// Writes a replay in the recording format (`t_s`, per axis set, sim, current, kp, kf).
pub fn write_replay(ts: f64, replayed: &[Replayed], out: impl Write) -> Result<(), WorkerError> {
    let mut w = csv::Writer::from_writer(out);
    let mut header = vec!["t_s".to_string()];
    for r in replayed {
        let (a, unit) = (r.axis.name(), if r.axis.is_rotary() { "rad" } else { "mm" });
        header.extend([
            format!("{a}_set_{unit}"),
            format!("{a}_sim_{unit}"),
            format!("{a}_current_a"),
            format!("{a}_kp"),
            format!("{a}_kf"),
        ]);
    }
    w.write_record(&header)?;
    let n = replayed.first().map_or(0, |r| r.record.len());
    for k in 0..n {
        let mut row = vec![format!("{:.6}", k as f64 * ts)];
        for r in replayed {
            let g = r.record.gains[k];
            row.extend([
                r.record.setpoints[k].to_string(),
                r.samples[k].position.to_string(),
                r.samples[k].current.to_string(),
                g.kp.to_string(),
                g.kf.to_string(),
            ]);
        }
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

/// The G-code of an excitation move for `axis`: from rest, back-and-forth strokes of
/// `stroke` (mm, or degrees on a rotary axis) at five rising feeds, each pair of strokes followed
/// by a rest. Run it with the gains you want to fit at, record it, and `identify` the trace:
/// reversals excite Coulomb friction, the rising feeds viscous friction, the starts and stops
/// the inertia, and the rests the load torque.
pub fn excitation_gcode(axis: Axis, stroke: f64) -> String {
    let word = axis.to_string();
    let feeds: [f64; 5] = if axis.is_rotary() {
        [200.0, 500.0, 1000.0, 2000.0, 4000.0]
    } else {
        [500.0, 1000.0, 2000.0, 4000.0, 8000.0]
    };
    let mut g = String::new();
    let _ = writeln!(g, "%");
    let _ = writeln!(
        g,
        "(OGA excitation of axis {word}: strokes of {stroke} at feeds {} mm/min, rests between)",
        feeds.map(|f| f.to_string()).join(", ")
    );
    let _ = writeln!(
        g,
        "(record setpoint, position and current of {word} and fit with oga-worker identify)"
    );
    let _ = writeln!(g, "G90 G21 G94");
    // Off the C axis, so that turning C moves the tool tip.
    let start = if axis == Axis::Z { 100.0 } else { 0.0 };
    let _ = writeln!(g, "G1 X50 Y0 Z100 A0 C0 F1000");
    let _ = writeln!(g, "G4 P0.5");
    for feed in feeds {
        for _ in 0..2 {
            let _ = writeln!(g, "G1 {word}{} F{feed}", start + stroke);
            let _ = writeln!(g, "G1 {word}{start}");
        }
        let _ = writeln!(g, "G4 P0.3");
    }
    let _ = writeln!(g, "M30");
    let _ = writeln!(g, "%");
    g
}

//! The per-sample CSV trace of a simulated run, so anyone can check the numbers.

use crate::WorkerError;
use oga_engine::axis::Gains;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::trajectory::{Machine, Run};
use std::io::Write;

/// Writes one row per IPO sample: `t_s`, per axis setpoint, simulated position, motor current
/// and the gains, reference and simulated `C_L` and `C_C`, `ε_C` in mm and the cutting flag.
/// `gains` has one entry per sample. The per-axis columns are the recording format ([`crate::recording`]), so the trace can be
/// identified and replayed.
pub fn write_trace(
    machine: &Machine,
    run: &Run,
    gains: &[PerAxis<Gains>],
    out: impl Write,
) -> Result<(), WorkerError> {
    let mut w = csv::Writer::from_writer(out);
    let mut header = vec!["t_s".to_string()];
    for a in Axis::ALL {
        let unit = if a.is_rotary() { "rad" } else { "mm" };
        header.push(format!("{a}_set_{unit}"));
        header.push(format!("{a}_sim_{unit}"));
        header.push(format!("{a}_current_a"));
        header.push(format!("{a}_kp"));
        header.push(format!("{a}_kf"));
    }
    for p in ["cl_ref", "cl_sim", "cc_ref", "cc_sim"] {
        for c in ["x", "y", "z"] {
            header.push(format!("{p}_{c}_mm"));
        }
    }
    header.push("eps_c_mm".into());
    header.push("cutting".into());
    w.write_record(&header)?;
    let ts = machine.profile.ipo_period_s;
    let t = &machine.trajectory;
    let r = &machine.reference;
    for (k, g) in gains.iter().enumerate().take(t.len()) {
        let mut row = vec![format!("{:.6}", k as f64 * ts)];
        for a in Axis::ALL {
            row.push(t.setpoints[k][a.index()].to_string());
            row.push(run.samples[a][k].position.to_string());
            row.push(run.samples[a][k].current.to_string());
            row.push(g[a].kp.to_string());
            row.push(g[a].kf.to_string());
        }
        for p in [
            &r.cl.points()[k],
            &run.errors.cl[k],
            &r.cc.points()[k],
            &run.errors.cc[k],
        ] {
            row.extend(p.iter().map(|v| v.to_string()));
        }
        row.push(run.errors.eps_c[k].to_string());
        row.push(u8::from(t.cutting[k]).to_string());
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

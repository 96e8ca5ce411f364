//! The files `oga-worker run` writes besides the report: the schedule, the plots, the series
//! behind them and the LinuxCNC export.

use super::{schedule_doc, JobOutcome};
use crate::WorkerError;

/// Where `oga-worker run` writes its outputs besides the report.
#[derive(Debug)]
pub struct Outputs {
    /// The schedule: JSON by a `.json` extension, else CSV.
    pub schedule: Option<std::path::PathBuf>,
    /// A directory for the plots, one SVG each.
    pub plots: Option<std::path::PathBuf>,
    /// The series behind the plots, JSON ([`oga_api::figures::Figures`]).
    pub figures: Option<std::path::PathBuf>,
    /// A directory for the LinuxCNC export (`oga.halstreamer`, `oga.hal`).
    pub linuxcnc: Option<std::path::PathBuf>,
    /// LinuxCNC servo period, s.
    pub servo_period_s: f64,
    /// LinuxCNC axis → joint map.
    pub joints: oga_api::export::JointMap,
}

impl JobOutcome {
    /// Writes what `outputs` asks for.
    pub fn write(&self, outputs: &Outputs) -> Result<(), WorkerError> {
        let doc = schedule_doc(&self.prepared.machine, &self.schedule);
        let write = |path: &std::path::Path, text: &str| {
            std::fs::write(path, text).map_err(|e| WorkerError::File {
                path: path.display().to_string(),
                message: e.to_string(),
            })
        };
        let create_dir = |dir: &std::path::Path| {
            std::fs::create_dir_all(dir).map_err(|e| WorkerError::File {
                path: dir.display().to_string(),
                message: e.to_string(),
            })
        };
        if let Some(path) = &outputs.schedule {
            let text = if path.extension().is_some_and(|e| e == "json") {
                serde_json::to_string_pretty(&doc).expect("schedules serialise")
            } else {
                doc.to_csv()
            };
            write(path, &text)?;
        }
        if let Some(dir) = &outputs.plots {
            create_dir(dir)?;
            let plots = oga_plots::all(&self.figures()).map_err(|message| WorkerError::File {
                path: dir.display().to_string(),
                message,
            })?;
            for p in plots {
                write(&dir.join(format!("{}.svg", p.name)), &p.svg)?;
            }
        }
        if let Some(path) = &outputs.figures {
            write(
                path,
                &serde_json::to_string(&self.figures()).expect("figures serialise"),
            )?;
        }
        if let Some(dir) = &outputs.linuxcnc {
            use oga_api::export::{hal_snippet, halstreamer};
            create_dir(dir)?;
            let (servo, map) = (outputs.servo_period_s, &outputs.joints);
            write(
                &dir.join("oga.halstreamer"),
                &halstreamer(&doc, servo, map)?,
            )?;
            write(
                &dir.join("oga.hal"),
                &hal_snippet(&doc, servo, map, "oga.halstreamer")?,
            )?;
        }
        Ok(())
    }
}

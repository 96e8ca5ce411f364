//! The offline subcommands: build the `wave` job, analyse stability, simulate a job.

use crate::WorkerError;
use oga_api::spec::{program_job_json, JobSpec, PreparedSpec, TrajectorySpec};
use oga_api::wire::ScheduleDoc;
use oga_engine::axis::Gains;
use oga_engine::axis::PerAxis;
use oga_engine::contour::ErrorSummary;
use oga_engine::kinematics::fkt_joints;
use oga_engine::plan::PlanSummary;
use oga_engine::profile::MachineProfile;
use oga_engine::program::{self, Notes, ProgramFormat};
use oga_engine::search::Schedule;
use oga_engine::stability::{self, AxisStability};
use oga_engine::trajectory::{Machine, Run};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The paper's fixed gains (Table 3) for Y, Z, A; the profile's defaults elsewhere.
pub fn paper_gains(profile: &MachineProfile) -> PerAxis<Gains> {
    let mut g = profile.axes.map(|_, p| p.default_gains);
    g.y = Gains { kp: 1.2, kf: 0.9 };
    g.z = Gains { kp: 1.8, kf: 0.8 };
    g.a = Gains { kp: 1.0, kf: 0.9 };
    g
}

/// The complete job spec of the `wave` benchmark with `passes` passes.
pub fn example_wave(passes: usize) -> JobSpec {
    JobSpec::wave_example(passes)
}

/// A benchmark part's tool path written as a program (APT with its `CUTTER/`, or G-code in the
/// built-in machine's axes); `name` names it in errors.
pub fn example_program(
    spec: &JobSpec,
    name: &str,
    format: ProgramFormat,
) -> Result<String, WorkerError> {
    let profile = spec.validate()?;
    let TrajectorySpec::Toolpath(toolpath) = &spec.trajectory else {
        unreachable!("the benchmark parts are tool paths")
    };
    program::write(format, toolpath, spec.tool.as_ref(), &profile).map_err(|message| {
        WorkerError::File {
            path: format!("{name}.{}", format.name()),
            message,
        }
    })
}

/// Reads a file to text, naming it in the error.
pub fn read_text(path: &Path) -> Result<String, WorkerError> {
    std::fs::read_to_string(path).map_err(|e| WorkerError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Loads and validates a job: the spec file, its trajectory replaced by `program` when one is
/// given (a job file is then optional: the built-in machine and the program's `CUTTER/`).
pub fn load_job(
    job: Option<&Path>,
    program: Option<(&Path, Option<ProgramFormat>)>,
) -> Result<(JobSpec, MachineProfile), WorkerError> {
    let in_file = |path: &Path| {
        let path = path.display().to_string();
        move |e: oga_engine::error::FieldError| WorkerError::File {
            path: path.clone(),
            message: e.to_string(),
        }
    };
    let spec = match (job, program) {
        (Some(path), None) => JobSpec::from_json(&read_text(path)?).map_err(in_file(path))?,
        (job, Some((path, format))) => {
            let format = format
                .or_else(|| ProgramFormat::from_path(&path.to_string_lossy()))
                .ok_or_else(|| WorkerError::File {
                    path: path.display().to_string(),
                    message: "cannot tell the format from the extension (.apt/.cl or                               .nc/.gcode); give --format apt|gcode"
                        .into(),
                })?;
            let rest = match job {
                None => None,
                Some(job) => match serde_json::from_str(&read_text(job)?) {
                    Ok(serde_json::Value::Object(o)) => Some(o),
                    Ok(_) => {
                        return Err(WorkerError::File {
                            path: job.display().to_string(),
                            message: "a job spec is a JSON object".into(),
                        })
                    }
                    Err(e) => {
                        return Err(WorkerError::File {
                            path: job.display().to_string(),
                            message: e.to_string(),
                        })
                    }
                },
            };
            let json = program_job_json(rest, format, read_text(path)?).to_string();
            JobSpec::from_json(&json).map_err(in_file(job.unwrap_or(path)))?
        }
        (None, None) => {
            return Err(WorkerError::File {
                path: "job".into(),
                message: "give a job spec file or --program".into(),
            })
        }
    };
    let profile = spec.validate().map_err(in_file(
        program.map_or_else(|| job.expect("checked"), |p| p.0),
    ))?;
    Ok((spec, profile))
}

/// Loads a machine profile file: TOML by its `.toml` extension, else JSON.
pub fn load_profile(path: &Path) -> Result<MachineProfile, WorkerError> {
    let text = read_text(path)?;
    let parsed = if path.extension().is_some_and(|e| e == "toml") {
        MachineProfile::from_toml_str(&text)
    } else {
        MachineProfile::from_json_str(&text)
    };
    parsed.map_err(|e| WorkerError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// `stability` report: per axis margins at both ends of the KP range and the KP bound.
#[derive(Debug, Serialize)]
pub struct StabilityReport {
    pub machine: String,
    pub stability: BTreeMap<String, AxisStability>,
}

pub fn stability_report(profile: &MachineProfile) -> StabilityReport {
    let analysis = stability::analyse(profile);
    StabilityReport {
        machine: profile.name.clone(),
        stability: analysis
            .iter()
            .map(|(a, s)| (a.name().to_string(), *s))
            .collect(),
    }
}

impl std::fmt::Display for StabilityReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "Stability of the position loops of {} (Eq. 17: GM ≥ 15 dB, PM ≥ 70°)",
            self.machine
        )?;
        writeln!(
            f,
            "axis  KP range      GM@min  PM@min  GM@max  PM@max  stable KP bound"
        )?;
        // In machine-axis order, X Y Z A C.
        let ordered = oga_engine::axis::Axis::ALL
            .iter()
            .filter_map(|a| self.stability.get_key_value(a.name()));
        for (axis, s) in ordered {
            writeln!(
                f,
                "{:<4}  [{:.2}, {:.2}]  {:5.1} dB {:5.1}°  {:5.1} dB {:5.1}°  {:.3}",
                axis.to_uppercase(),
                s.kp_range[0],
                s.kp_range[1],
                s.at_kp_min.gain_margin_db,
                s.at_kp_min.phase_margin_deg,
                s.at_kp_max.gain_margin_db,
                s.at_kp_max.phase_margin_deg,
                s.kp_max
            )?;
        }
        Ok(())
    }
}

/// What a job's trajectory was made from: its program's notes (when it is one) and what the
/// planner made of its tool path (unless it is setpoints).
#[derive(Clone, Debug, Default)]
pub struct Provenance {
    pub program: Option<Notes>,
    pub plan: Option<PlanSummary>,
}

/// The machine of a job with its planned trajectory, and where the trajectory came from.
pub fn build_machine(
    spec: &JobSpec,
    profile: MachineProfile,
) -> Result<(Machine, Provenance), WorkerError> {
    let PreparedSpec {
        tool,
        trajectory,
        program,
        plan,
    } = spec.prepare(&profile)?;
    trajectory.validate()?;
    Ok((
        spec.machine(profile, tool, trajectory)?,
        Provenance { program, plan },
    ))
}

pub use oga_api::report::TrajectorySummary;

/// Programmed and planned feed statistics over the cutting samples.
#[derive(Debug, Serialize)]
pub struct FeedSummary {
    pub programmed_mm_s: f64,
    pub planned_mean_mm_s: f64,
    pub planned_min_mm_s: f64,
    pub planned_max_mm_s: f64,
}

/// Every error of a run, summarised over the cutting samples.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    pub mean_abs_um: f64,
    pub rms_um: f64,
    pub max_abs_um: f64,
    pub p95_abs_um: f64,
    /// Tool-tip tracking error `e_t` (Eq. 1).
    pub tracking: ErrorSummary,
    /// Tool-tip contour error `ε_L` (Eq. 2).
    pub tool_tip_contour: ErrorSummary,
    /// Orientation error `ε_u` (Eq. 3), summarised in µrad.
    pub orientation_urad: ErrorSummary,
}

impl RunSummary {
    pub fn of(run: &Run, cutting: &[bool]) -> Self {
        let c = run.contour_summary(cutting);
        RunSummary {
            mean_abs_um: c.mean_abs_um,
            rms_um: c.rms_um,
            max_abs_um: c.max_abs_um,
            p95_abs_um: c.p95_abs_um,
            tracking: ErrorSummary::of(&run.errors.e_t, cutting),
            tool_tip_contour: ErrorSummary::of(&run.errors.eps_l, cutting),
            orientation_urad: ErrorSummary::of(&run.errors.eps_u, cutting),
        }
    }
}

pub fn trajectory_summary(machine: &Machine, plan: Option<&PlanSummary>) -> TrajectorySummary {
    let t = &machine.trajectory;
    TrajectorySummary {
        samples: t.len(),
        cutting_samples: t.cutting.iter().filter(|&&c| c).count(),
        duration_s: t.duration_s(machine.profile.ipo_period_s),
        path_length_mm: *machine.reference.s_mm.last().unwrap_or(&0.0),
        moving_axes: t.moving_axes(),
        plan: plan.cloned(),
    }
}

/// Planned tool-tip feed per sample, mm/s (backward difference of the reference tool tip).
pub fn planned_feed(machine: &Machine) -> Vec<f64> {
    let cl = machine.reference.cl.points();
    let ts = machine.profile.ipo_period_s;
    (0..cl.len())
        .map(|k| {
            if k == 0 {
                0.0
            } else {
                (cl[k] - cl[k - 1]).norm() / ts
            }
        })
        .collect()
}

pub fn feed_summary(machine: &Machine) -> FeedSummary {
    let feed = planned_feed(machine);
    let t = &machine.trajectory;
    let cutting: Vec<f64> = feed
        .iter()
        .zip(&t.cutting)
        .filter(|(_, &c)| c)
        .map(|(f, _)| *f)
        .collect();
    let n = cutting.len().max(1) as f64;
    FeedSummary {
        programmed_mm_s: t.programmed_feed_mm_s.iter().cloned().fold(0.0, f64::max),
        planned_mean_mm_s: cutting.iter().sum::<f64>() / n,
        planned_min_mm_s: cutting.iter().cloned().fold(f64::INFINITY, f64::min),
        planned_max_mm_s: cutting.iter().cloned().fold(0.0, f64::max),
    }
}

/// `simulate` report.
#[derive(Debug, Serialize)]
pub struct SimulateReport {
    pub machine: String,
    pub gains: BTreeMap<String, Gains>,
    pub trajectory: TrajectorySummary,
    /// What the program's reader applied, ignored and took from the job.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub program: Option<Notes>,
    pub feed: FeedSummary,
    #[serde(rename = "ref")]
    pub reference: RunSummary,
    /// The run with a given schedule (`simulate --schedule`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub schedule: Option<ScheduledRun>,
}

/// A schedule replayed on the job.
#[derive(Debug, Serialize)]
pub struct ScheduledRun {
    /// The schedule file.
    pub file: String,
    /// Improvement of the mean `|ε_C|` over the constant-gain run above, %.
    pub improvement_pct: f64,
    #[serde(flatten)]
    pub run: RunSummary,
}

/// The gains `simulate` uses: the job's reference gains, else the paper's fixed gains.
pub fn simulate_gains(spec: &JobSpec, profile: &MachineProfile) -> PerAxis<Gains> {
    let paper = paper_gains(profile);
    spec.reference_gains.map_or(paper, |g| g.or(&paper))
}

/// Gains as a JSON object keyed by axis name.
pub fn gains_map(g: &PerAxis<Gains>) -> BTreeMap<String, Gains> {
    g.iter().map(|(a, g)| (a.name().to_string(), *g)).collect()
}

/// Plans and simulates a job with constant gains, and with `schedule` when one is given: the
/// returned run and gains are the schedule's then.
pub fn simulate(
    spec: &JobSpec,
    profile: MachineProfile,
    schedule: Option<(&str, &ScheduleDoc)>,
) -> Result<(Machine, Run, Schedule, SimulateReport), WorkerError> {
    let gains = simulate_gains(spec, &profile);
    let (machine, provenance) = build_machine(spec, profile)?;
    let run = machine.simulate_constant(gains);
    let cutting = &machine.trajectory.cutting;
    let mut report = SimulateReport {
        machine: machine.profile.name.clone(),
        gains: gains_map(&gains),
        trajectory: trajectory_summary(&machine, provenance.plan.as_ref()),
        program: provenance.program,
        feed: feed_summary(&machine),
        reference: RunSummary::of(&run, cutting),
        schedule: None,
    };
    let Some((file, doc)) = schedule else {
        let constant = vec![gains; machine.trajectory.len()];
        return Ok((machine, run, constant, report));
    };
    let schedule = scheduled_gains(spec, &machine, doc).map_err(|message| WorkerError::File {
        path: file.to_string(),
        message,
    })?;
    let scheduled = machine.simulate(|k| schedule[k]);
    let summary = RunSummary::of(&scheduled, cutting);
    let r = report.reference.mean_abs_um;
    report.schedule = Some(ScheduledRun {
        file: file.to_string(),
        improvement_pct: oga_engine::contour::improvement_pct(r, summary.mean_abs_um),
        run: summary,
    });
    Ok((machine, scheduled, schedule, report))
}

/// A schedule file: JSON by a `.json` extension (the API's and `run --schedule x.json`'s
/// document), else the CSV of `run --schedule x.csv` and `GET …/schedule?format=csv`.
pub fn load_schedule(path: &Path) -> Result<ScheduleDoc, WorkerError> {
    let text = read_text(path)?;
    let parsed = if path.extension().is_some_and(|e| e == "json") {
        let de = &mut serde_json::Deserializer::from_str(&text);
        serde_path_to_error::deserialize(de).map_err(|e| format!("{}: {}", e.path(), e.inner()))
    } else {
        ScheduleDoc::from_csv(&text)
    };
    parsed.map_err(|message| WorkerError::File {
        path: path.display().to_string(),
        message,
    })
}

/// The per-sample gains of `doc` for `machine`'s trajectory: the axes it lists from its rows,
/// every other axis at the job's starting gains ([`JobSpec::start_gains`]). Each row is checked against
/// the profile's ranges (Eq. 20); the error names the row and the axis.
pub fn scheduled_gains(
    spec: &JobSpec,
    machine: &Machine,
    doc: &ScheduleDoc,
) -> Result<Schedule, String> {
    let n = machine.trajectory.len();
    if doc.rows.len() != n {
        return Err(format!(
            "{} rows, but the job's trajectory has {n} samples: is it this job's schedule?",
            doc.rows.len()
        ));
    }
    let ts = machine.profile.ipo_period_s;
    if (doc.ipo_period_s - ts).abs() > 1e-12 {
        return Err(format!(
            "sampled every {} s, the profile's IPO period is {ts} s",
            doc.ipo_period_s
        ));
    }
    let start = spec.start_gains(&machine.profile);
    doc.rows
        .iter()
        .enumerate()
        .map(|(k, row)| {
            if row.gains.len() != doc.axes.len() {
                return Err(format!(
                    "row {k}: {} gain pairs for {} axes",
                    row.gains.len(),
                    doc.axes.len()
                ));
            }
            let mut g = start;
            for (&axis, &[kp, kf]) in doc.axes.iter().zip(&row.gains) {
                let p = &machine.profile.axes[axis];
                let gains = Gains { kp, kf };
                gains
                    .validate_in(p.kp_range, p.kf_range)
                    .map_err(|e| format!("row {k}, axis {axis}: {e}"))?;
                g[axis] = gains;
            }
            Ok(g)
        })
        .collect()
}

impl std::fmt::Display for SimulateReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let t = &self.trajectory;
        writeln!(f, "machine      {}", self.machine)?;
        writeln!(
            f,
            "trajectory   {} samples ({} cutting), {:.3} s, tool-tip path {:.1} mm",
            t.samples, t.cutting_samples, t.duration_s, t.path_length_mm
        )?;
        writeln!(
            f,
            "feed         programmed {:.1} mm/s; planned while cutting mean {:.1}, min {:.1}, max {:.1} mm/s",
            self.feed.programmed_mm_s,
            self.feed.planned_mean_mm_s,
            self.feed.planned_min_mm_s,
            self.feed.planned_max_mm_s
        )?;
        if let Some(plan) = &t.plan {
            writeln!(f, "{plan}")?;
        }
        let gains: Vec<String> = self
            .gains
            .iter()
            .filter(|(a, _)| t.moving_axes.iter().any(|m| m.name() == a.as_str()))
            .map(|(a, g)| format!("{} {:.2}/{:.2}", a.to_uppercase(), g.kp, g.kf))
            .collect();
        writeln!(f, "gains KP/KF  {}", gains.join(", "))?;
        let r = &self.reference;
        writeln!(
            f,
            "|ε_C| µm     mean {:.3}  rms {:.3}  max {:.3}  p95 {:.3}",
            r.mean_abs_um, r.rms_um, r.max_abs_um, r.p95_abs_um
        )?;
        writeln!(
            f,
            "e_t µm       mean {:.3}  max {:.3}",
            r.tracking.mean_abs_um, r.tracking.max_abs_um
        )?;
        write!(
            f,
            "ε_L µm       mean {:.3}  max {:.3}",
            r.tool_tip_contour.mean_abs_um, r.tool_tip_contour.max_abs_um
        )?;
        if let Some(s) = &self.schedule {
            let r = &s.run;
            write!(
                f,
                "\nschedule     {}\n|ε_C| µm     mean {:.3}  rms {:.3}  max {:.3}  p95 {:.3}  \
                 ({:.1} % better than the constant gains)\ne_t µm       mean {:.3}  max {:.3}",
                s.file,
                r.mean_abs_um,
                r.rms_um,
                r.max_abs_um,
                r.p95_abs_um,
                s.improvement_pct,
                r.tracking.mean_abs_um,
                r.tracking.max_abs_um
            )?;
        }
        Ok(())
    }
}

/// Tool-tip points of a run, for traces.
pub fn simulated_tool_tips(machine: &Machine, run: &Run) -> Vec<oga_engine::Vector3<f64>> {
    run.positions
        .iter()
        .map(|q| fkt_joints(machine.profile.table_height_mm, q).cl)
        .collect()
}

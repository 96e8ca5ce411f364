//! The subcommands of `oga-worker`, one function each. `main.rs` parses the arguments and calls
//! them; each returns the text for standard output, and writes notes and summaries to standard
//! error itself.

use crate::recording::Recording;
use crate::{identify, job, offline, WorkerError};
use oga_api::identification::Identification;
use oga_api::spec::JobSpec;
use oga_engine::axis::Axis;
use oga_engine::profile::MachineProfile;
use oga_engine::program::ProgramFormat;
use std::path::{Path, PathBuf};

/// A CAM program in place of the spec's trajectory: its path and, when the extension does not
/// tell, its format.
pub type ProgramFile<'a> = Option<(&'a Path, Option<ProgramFormat>)>;

/// `example wave|cone`: a benchmark part as its JSON job spec or as a program (`format` is
/// `json`, `apt` or `gcode`).
pub fn example(spec: &JobSpec, name: &str, format: &str) -> Result<String, WorkerError> {
    Ok(match ProgramFormat::from_name(format) {
        None => format!(
            "{}\n",
            serde_json::to_string_pretty(spec).expect("spec serialises")
        ),
        Some(format) => offline::example_program(spec, name, format)?,
    })
}

/// `example excitation`: the G-code of an excitation move of `axis` with strokes of `stroke`
/// (mm, degrees on A and C), or (`format` `json`) a job spec holding it.
pub fn excitation(axis: &str, stroke: f64, format: &str) -> Result<String, WorkerError> {
    if !(stroke.is_finite() && stroke > 0.0) {
        return Err(WorkerError::File {
            path: "--stroke".into(),
            message: format!("must be a positive number, got {stroke}"),
        });
    }
    let axis = Axis::parse(axis).ok_or_else(|| WorkerError::File {
        path: "--axis".into(),
        message: format!("`{axis}`: unknown axis; use x, y, z, a or c"),
    })?;
    let gcode = identify::excitation_gcode(axis, stroke);
    if format != "json" {
        return Ok(gcode);
    }
    let spec = serde_json::json!({
        "name": format!("excitation {}", axis.name()),
        "machine": { "builtin": oga_engine::profile::MIKRON_UCP710 },
        "tool": { "torus_radius_mm": 0.0, "tube_radius_mm": 5.0 },
        "trajectory": { "program": { "format": "gcode", "text": gcode } },
    });
    Ok(format!(
        "{}\n",
        serde_json::to_string_pretty(&spec).expect("spec serialises")
    ))
}

/// What `identify` fits, and to what.
pub struct IdentifyArgs {
    /// The recorded trace (CSV).
    pub trace: PathBuf,
    /// Axis names to fit (`x` … `c`).
    pub axes: Vec<String>,
    /// The base profile; the built-in one by default.
    pub profile: Option<PathBuf>,
    /// Gains active in the recording, e.g. `y=1.2/0.9`.
    pub gains: Option<String>,
    pub options: oga_engine::identify::IdentifyOptions,
    /// A directory for the measured-vs-fitted overlays.
    pub plots: Option<PathBuf>,
}

/// `identify`: the fit as JSON, its summary on standard error.
pub fn identify(args: IdentifyArgs) -> Result<String, WorkerError> {
    let base = profile_or_builtin(args.profile.as_deref())?;
    let gains = identify::parse_gains(
        args.gains.as_deref().unwrap_or(""),
        base.axes.map(|_, p| p.default_gains),
    )?;
    let axes = args
        .axes
        .iter()
        .map(|a| {
            Axis::parse(a.trim()).ok_or_else(|| WorkerError::File {
                path: "--axis".into(),
                message: format!("`{a}`: unknown axis; use x, y, z, a or c"),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let recording = Recording::read(&args.trace, base.ipo_period_s)?;
    let name = args.trace.display().to_string();
    let (document, fitted) =
        identify::identify_axes(&recording, &name, &base, &axes, &gains, args.options)?;
    if let Some(dir) = args.plots {
        identify::write_plots(&dir, base.ipo_period_s, &fitted)?;
    }
    eprint!("{}", identify::summary(&document));
    Ok(format!(
        "{}\n",
        serde_json::to_string_pretty(&document).expect("identification serialises")
    ))
}

/// `profile show`: the built-in profile as JSON.
pub fn profile_show() -> String {
    format!(
        "{}\n",
        serde_json::to_string_pretty(&MachineProfile::mikron_ucp710()).expect("profile serialises")
    )
}

/// `profile merge`: `base` with the fitted parameters of `fits` set (later files win),
/// validated, renamed to `name` if given; the merge's notes on standard error.
pub fn profile_merge(
    base: &Path,
    fits: &[PathBuf],
    name: Option<String>,
) -> Result<String, WorkerError> {
    let base = offline::load_profile(base)?;
    let fits = fits
        .iter()
        .map(|path| {
            Identification::from_json(&offline::read_text(path)?).map_err(|e| WorkerError::File {
                path: path.display().to_string(),
                message: e.to_string(),
            })
        })
        .collect::<Result<Vec<_>, WorkerError>>()?;
    let (mut merged, notes) = oga_api::identification::merge(&base, &fits)?;
    for note in notes {
        eprintln!("oga-worker: {note}");
    }
    if let Some(name) = name {
        merged.name = name;
    }
    Ok(format!(
        "{}\n",
        serde_json::to_string_pretty(&merged).expect("profile serialises")
    ))
}

/// `stability`: every axis's margins and stable-admissible KP bound, as text or JSON.
pub fn stability(machine: Option<&Path>, json: bool) -> Result<String, WorkerError> {
    let profile = profile_or_builtin(machine)?;
    let report = offline::stability_report(&profile);
    Ok(if json {
        format!(
            "{}\n",
            serde_json::to_string_pretty(&report).expect("report serialises")
        )
    } else {
        report.to_string()
    })
}

/// How `join` connects and computes.
pub struct JoinArgs {
    pub server: String,
    pub token: Option<String>,
    /// Compute threads (all cores by default).
    pub threads: Option<usize>,
    /// The worker's name; `<host>-<pid>` by default.
    pub name: Option<String>,
    /// The delivery spool; under the temporary directory by default.
    pub spool: Option<PathBuf>,
    /// Niceness to compute at (0: unchanged).
    pub nice: i32,
}

/// `join`: claims and runs tasks until ctrl-c or SIGTERM, then prints its accounting on standard
/// error.
pub fn join(args: JoinArgs) -> Result<String, WorkerError> {
    // First, so every thread the worker starts inherits it (Linux keeps a niceness per thread).
    if args.nice > 0 {
        if let Err(e) = crate::lower_priority(args.nice) {
            eprintln!(
                "oga-worker: cannot lower the priority to nice {}: {e}",
                args.nice
            );
        }
    }
    global_threads(args.threads)?;
    let host = hostname();
    let name = args.name.unwrap_or_else(|| default_worker_name(&host));
    let spool = args
        .spool
        .unwrap_or_else(|| std::env::temp_dir().join("oga-worker-spool").join(&name));
    let options = crate::join::JoinOptions {
        name,
        host,
        server: args.server,
        token: args.token.filter(|t| !t.is_empty()),
        poll: std::time::Duration::from_millis(250),
        spool,
    };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst)).map_err(
        |e| WorkerError::File {
            path: "signal handler".into(),
            message: e.to_string(),
        },
    )?;
    let account = crate::join::join(&options, &stop)?;
    eprintln!(
        "oga-worker {}: accounting {}",
        options.name,
        serde_json::to_string(&account).expect("accounts serialise")
    );
    Ok(String::new())
}

/// `run`: a whole job in one process; the outputs written, the report as text or JSON.
/// `progress(done, total)` is called after each search step.
pub fn run(
    job_file: Option<&Path>,
    program: ProgramFile<'_>,
    threads: Option<usize>,
    outputs: &job::Outputs,
    json: bool,
    progress: &mut (dyn FnMut(usize, usize) + Send),
) -> Result<String, WorkerError> {
    global_threads(threads)?;
    let (spec, profile) = offline::load_job(job_file, program)?;
    let outcome = crate::on_pool(|| job::run_job(&spec, profile, progress))?;
    outcome.write(outputs)?;
    Ok(if json {
        format!(
            "{}\n",
            serde_json::to_string_pretty(&outcome.report).expect("report serialises")
        )
    } else {
        format!("{}\n", outcome.report)
    })
}

/// `simulate --replay`: a recorded trace replayed on the profile, its residuals as text or JSON;
/// the per-sample replay written to `trace` if given.
pub fn replay(
    recorded: &Path,
    profile: Option<&Path>,
    gains: Option<&str>,
    json: bool,
    trace: Option<&Path>,
) -> Result<String, WorkerError> {
    let profile = profile_or_builtin(profile)?;
    let gains = identify::parse_gains(
        gains.unwrap_or(""),
        profile.axes.map(|_, p| p.default_gains),
    )?;
    let recording = Recording::read(recorded, profile.ipo_period_s)?;
    let replayed = identify::replay(&recording, &profile, &gains)?;
    if let Some(path) = trace {
        let file = create(path)?;
        identify::write_replay(
            profile.ipo_period_s,
            &replayed,
            std::io::BufWriter::new(file),
        )?;
    }
    if json {
        let residuals: std::collections::BTreeMap<_, _> = replayed
            .iter()
            .map(|r| (r.axis.name(), r.residuals))
            .collect();
        let report = serde_json::json!({
            "machine": profile.name,
            "trace": recorded.display().to_string(),
            "samples": replayed.first().map_or(0, |r| r.record.len()),
            "residuals": residuals,
        });
        return Ok(format!(
            "{}\n",
            serde_json::to_string_pretty(&report).expect("report serialises")
        ));
    }
    let mut text = format!(
        "machine {} replaying {}\n",
        profile.name,
        recorded.display()
    );
    for r in &replayed {
        text += &format!(
            "axis {}: {}\n",
            r.axis,
            identify::residual_line(r.axis.name(), &r.residuals)
        );
    }
    Ok(text)
}

/// `simulate`: a job's trajectory at constant gains, or with a `schedule`, as text or JSON; the
/// per-sample trace written to `trace` if given. `profile` replaces the job's machine.
pub fn simulate(
    job_file: Option<&Path>,
    program: ProgramFile<'_>,
    profile: Option<&Path>,
    schedule: Option<&Path>,
    json: bool,
    trace: Option<&Path>,
) -> Result<String, WorkerError> {
    let (mut spec, mut machine_profile) = offline::load_job(job_file, program)?;
    if let Some(path) = profile {
        machine_profile = offline::load_profile(path)?;
        spec.machine = oga_api::MachineSpec::Profile(Box::new(machine_profile.clone()));
        machine_profile = spec.validate().map_err(|e| WorkerError::File {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
    }
    let doc = schedule
        .map(|path| {
            Ok::<_, WorkerError>((path.display().to_string(), offline::load_schedule(path)?))
        })
        .transpose()?;
    let (machine, run, gains, report) = offline::simulate(
        &spec,
        machine_profile,
        doc.as_ref().map(|(name, doc)| (name.as_str(), doc)),
    )?;
    if let Some(path) = trace {
        let file = create(path)?;
        crate::trace::write_trace(&machine, &run, &gains, std::io::BufWriter::new(file))?;
    }
    Ok(if json {
        format!(
            "{}\n",
            serde_json::to_string_pretty(&report).expect("report serialises")
        )
    } else {
        format!("{report}\n")
    })
}

/// `--name`, checked as the server checks it.
pub fn worker_name(name: &str) -> Result<String, String> {
    match oga_api::wire::worker_name_problem(name) {
        None => Ok(name.to_string()),
        Some(problem) => Err(format!("a worker name {problem}")),
    }
}

/// `<host>-<pid>`, with what a worker name cannot hold replaced and the host cut to fit.
pub fn default_worker_name(host: &str) -> String {
    let pid = std::process::id().to_string();
    let host: String = host
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(63 - pid.len())
        .collect();
    format!("{host}-{pid}")
}

/// Sizes rayon's global pool to `threads` (at least 1); all cores when `None`.
fn global_threads(threads: Option<usize>) -> Result<(), WorkerError> {
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()?;
    }
    Ok(())
}

fn profile_or_builtin(path: Option<&Path>) -> Result<MachineProfile, WorkerError> {
    match path {
        Some(path) => offline::load_profile(path),
        None => Ok(MachineProfile::mikron_ucp710()),
    }
}

fn hostname() -> String {
    std::env::var("HOSTNAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into())
}

fn create(path: &Path) -> Result<std::fs::File, WorkerError> {
    std::fs::File::create(path).map_err(|e| WorkerError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

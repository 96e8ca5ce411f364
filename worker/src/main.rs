//! `oga-worker`: the OGA compute process.

use clap::{Parser, Subcommand};
use oga_api::identification::Identification;
use oga_api::spec::JobSpec;
use oga_engine::program::ProgramFormat;
use oga_worker::recording::Recording;
use oga_worker::WorkerError;
use oga_worker::{identify, job, offline};
use std::path::PathBuf;
use std::process::ExitCode;

/// Writes to stdout; a closed pipe (`oga-worker … | head`) ends the command quietly instead of
/// panicking.
fn emit(text: std::fmt::Arguments) -> Result<(), WorkerError> {
    use std::io::Write;
    match std::io::stdout().lock().write_fmt(text) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        result => Ok(result?),
    }
}

macro_rules! out {
    ($($t:tt)*) => { emit(format_args!($($t)*))? };
}

macro_rules! outln {
    ($($t:tt)*) => { emit(format_args!("{}\n", format_args!($($t)*)))? };
}

#[derive(Parser)]
#[command(
    name = "oga-worker",
    version,
    about = "OGA compute process: offline engine commands"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print a complete job spec JSON of a built-in benchmark.
    Example {
        #[command(subcommand)]
        example: Example,
    },
    /// Gain and phase margins of every axis and its stable-admissible KP bound.
    Stability {
        /// Machine profile file (JSON, or TOML by extension); the built-in profile by default.
        #[arg(long)]
        machine: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run a whole job in one process: prepare, search every segment, verify.
    Run {
        /// Job spec file (JSON); optional with --program.
        #[arg(required_unless_present = "program")]
        job: Option<PathBuf>,
        #[command(flatten)]
        program: ProgramArgs,
        /// Worker threads for the combinations (all cores by default).
        #[arg(long)]
        threads: Option<usize>,
        /// Print the JSON report.
        #[arg(long)]
        json: bool,
        /// Write the gain schedule: JSON by a `.json` extension, else CSV.
        #[arg(long)]
        schedule: Option<PathBuf>,
        /// Write the job's plots (SVG) into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
        /// Write the LinuxCNC export (oga.halstreamer, oga.hal) into this directory.
        #[arg(long)]
        linuxcnc: Option<PathBuf>,
        /// LinuxCNC servo period, s.
        #[arg(long, default_value_t = 0.001, requires = "linuxcnc")]
        servo_period: f64,
        /// LinuxCNC axis → joint map, e.g. y=1,z=2,a=3 (default x=0,y=1,z=2,a=3,c=4).
        #[arg(long, requires = "linuxcnc")]
        joints: Option<String>,
    },
    /// Join a server's queue: claim tasks, compute, heartbeat, deliver; SIGTERM checkpoints and
    /// releases the task.
    Join {
        /// Server URL, e.g. http://10.0.0.5:8080
        #[arg(long)]
        server: String,
        /// Worker bearer token.
        #[arg(long, env = "OGA_WORKER_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// Threads for the combinations (all cores by default).
        #[arg(long)]
        threads: Option<usize>,
        /// Worker name, 1–64 printable characters without `/`, `\` or `..` (host and process
        /// id by default).
        #[arg(long, value_parser = worker_name)]
        name: Option<String>,
        /// Directory where finished results wait until the server answers them
        /// (default: <temp dir>/oga-worker-spool/<name>).
        #[arg(long)]
        spool: Option<PathBuf>,
        /// CPU niceness of the worker (0–19; 0 keeps the priority it started with). A worker
        /// computes flat out; lowered, it yields to whatever else the machine runs — the server
        /// and its pages beside local workers, a CAM session on a workstation.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=19))]
        nice: i32,
    },
    /// Plan a job's trajectory and simulate it with constant gains; or, with --replay, simulate
    /// a recorded trace's setpoints on a profile and compare.
    Simulate {
        /// Job spec file (JSON); optional with --program or --replay.
        #[arg(required_unless_present_any = ["program", "replay"], conflicts_with = "replay")]
        job: Option<PathBuf>,
        #[command(flatten)]
        program: ProgramArgs,
        /// Machine profile file (JSON, or TOML by extension) in place of the spec's machine.
        #[arg(long)]
        profile: Option<PathBuf>,
        /// A recorded trace (CSV, see docs/reference.md): replay its setpoints with its gains and
        /// print how far the simulated position and current lie from the recorded ones.
        #[arg(long, conflicts_with = "program")]
        replay: Option<PathBuf>,
        /// Gains of the replayed trace where it has no `AXIS_kp`/`AXIS_kf` columns, e.g.
        /// y=1.2/0.9,z=1.8/0.8 (the profile's default gains otherwise).
        #[arg(long, requires = "replay")]
        gains: Option<String>,
        /// A gain schedule to simulate the job with (CSV or JSON by a `.json` extension, as
        /// `run --schedule` and `GET /v1/jobs/{id}/schedule` give it, or edited by hand);
        /// prints its contour error beside the constant gains' (the report's OGA figures).
        #[arg(long, conflicts_with = "replay")]
        schedule: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Write a per-sample CSV trace (of the schedule's run with --schedule).
        #[arg(long)]
        trace: Option<PathBuf>,
    },
    /// Fit an axis's drive parameters (J, B, Tc, load; optionally ωs, Kpv, Tn) to a recorded
    /// trace; prints the fit as JSON (for `profile merge`) and a summary on stderr.
    Identify {
        /// The recorded trace (CSV with a header; see docs/reference.md).
        trace: PathBuf,
        /// Axes to fit, e.g. --axis y --axis z or --axis y,z.
        #[arg(long = "axis", required = true, value_delimiter = ',')]
        axes: Vec<String>,
        /// Base profile (JSON, or TOML by extension): the start, and every value not fitted;
        /// the built-in profile by default.
        #[arg(long)]
        profile: Option<PathBuf>,
        /// Gains active in the recording where it has no `AXIS_kp`/`AXIS_kf` columns, e.g.
        /// y=1.2/0.9 (the profile's default gains otherwise).
        #[arg(long)]
        gains: Option<String>,
        /// Also fit the Coulomb smoothing speed ωs.
        #[arg(long)]
        fit_smoothing: bool,
        /// Also fit the velocity loop's Kpv and Tn (when the drive's settings are not known).
        #[arg(long)]
        fit_velocity_loop: bool,
        /// Write the measured-vs-fitted overlay of each axis (SVG) into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
    },
    /// Machine profiles as files.
    Profile {
        #[command(subcommand)]
        command: ProfileCommand,
    },
}

#[derive(Subcommand)]
enum ProfileCommand {
    /// Print the built-in profile as JSON: a base to edit or to identify against.
    Show,
    /// Print BASE with the parameters of `identify` outputs set (later files win), validated.
    Merge {
        /// Base profile (JSON, or TOML by extension).
        base: PathBuf,
        /// Outputs of `oga-worker identify`.
        #[arg(required = true)]
        fits: Vec<PathBuf>,
        /// Name of the merged profile (the base's name by default).
        #[arg(long)]
        name: Option<String>,
    },
}

#[derive(Subcommand)]
enum Example {
    /// The `wave` benchmark part (docs/model.md §11).
    Wave {
        /// Number of zig-zag finishing passes.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=200))]
        passes: u32,
        /// What to print: the JSON job spec, or the tool path as an APT/CL or G-code program.
        #[arg(long, default_value = "json", value_parser = ["json", "apt", "gcode"])]
        format: String,
    },
    /// The five-axis `cone` benchmark part after NAS 979 / ISO 10791-7 (docs/model.md §11): all five
    /// axes move while cutting.
    Cone {
        /// Number of constant-height finishing contours (1 mm apart).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=30))]
        passes: u32,
        /// What to print: the JSON job spec, or the tool path as an APT/CL or G-code program.
        #[arg(long, default_value = "json", value_parser = ["json", "apt", "gcode"])]
        format: String,
    },
    /// G-code of an excitation move for one axis (strokes at rising feeds with rests), to run
    /// on the machine while recording a trace for `identify`.
    Excitation {
        /// The axis to excite.
        #[arg(long, default_value = "y", value_parser = ["x", "y", "z", "a", "c"])]
        axis: String,
        /// Stroke, mm (degrees on A and C).
        #[arg(long, default_value_t = 20.0)]
        stroke: f64,
        /// What to print: the G-code for the machine, or a job spec holding it (with a
        /// ball-end tool) for `oga-worker simulate`.
        #[arg(long, default_value = "gcode", value_parser = ["gcode", "json"])]
        format: String,
    },
}

/// A CAM program in place of the spec's trajectory.
#[derive(clap::Args)]
struct ProgramArgs {
    /// APT/CL (.apt, .cl, .cls) or G-code (.nc, .gcode, .ngc) program; replaces the spec's
    /// trajectory. Without a job file: the built-in machine and the program's CUTTER/.
    #[arg(long)]
    program: Option<PathBuf>,
    /// The program's format when its extension does not tell.
    #[arg(long, requires = "program", value_parser = ["apt", "gcode"])]
    format: Option<String>,
}

impl ProgramArgs {
    fn get(&self) -> Option<(&std::path::Path, Option<ProgramFormat>)> {
        let format = self.format.as_deref().and_then(ProgramFormat::from_name);
        self.program.as_deref().map(|p| (p, format))
    }
}

/// Prints a benchmark part as its JSON job spec or as a program.
fn print_example(spec: &JobSpec, name: &str, format: &str) -> Result<(), WorkerError> {
    match ProgramFormat::from_name(format) {
        None => outln!(
            "{}",
            serde_json::to_string_pretty(spec).expect("spec serialises")
        ),
        Some(format) => out!("{}", offline::example_program(spec, name, format)?),
    }
    Ok(())
}

fn run(cli: Cli) -> Result<(), WorkerError> {
    match cli.command {
        Command::Example {
            example: Example::Wave { passes, format },
        } => print_example(&offline::example_wave(passes as usize), "wave", &format)?,
        Command::Example {
            example: Example::Cone { passes, format },
        } => print_example(&JobSpec::cone_example(passes as usize), "cone", &format)?,
        Command::Example {
            example:
                Example::Excitation {
                    axis,
                    stroke,
                    format,
                },
        } => {
            if !(stroke.is_finite() && stroke > 0.0) {
                return Err(WorkerError::File {
                    path: "--stroke".into(),
                    message: format!("must be a positive number, got {stroke}"),
                });
            }
            let axis = oga_engine::Axis::parse(&axis).expect("clap checked the axis");
            let gcode = identify::excitation_gcode(axis, stroke);
            if format == "json" {
                let spec = serde_json::json!({
                    "name": format!("excitation {}", axis.name()),
                    "machine": { "builtin": oga_engine::profile::MIKRON_UCP710 },
                    "tool": { "torus_radius_mm": 0.0, "tube_radius_mm": 5.0 },
                    "trajectory": { "program": { "format": "gcode", "text": gcode } },
                });
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&spec).expect("spec serialises")
                );
            } else {
                out!("{gcode}");
            }
        }
        Command::Identify {
            trace,
            axes,
            profile,
            gains,
            fit_smoothing,
            fit_velocity_loop,
            plots,
        } => {
            let base = load_profile_or_builtin(profile.as_deref())?;
            let gains = identify::parse_gains(
                gains.as_deref().unwrap_or(""),
                base.axes.map(|_, p| p.default_gains),
            )?;
            let axes = axes
                .iter()
                .map(|a| {
                    oga_engine::Axis::parse(a.trim()).ok_or_else(|| WorkerError::File {
                        path: "--axis".into(),
                        message: format!("`{a}`: unknown axis; use x, y, z, a or c"),
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            let recording = Recording::read(&trace, base.ipo_period_s)?;
            let options = oga_engine::identify::IdentifyOptions {
                smoothing: fit_smoothing,
                velocity_loop: fit_velocity_loop,
            };
            let name = trace.display().to_string();
            let (document, fitted) =
                identify::identify_axes(&recording, &name, &base, &axes, &gains, options)?;
            if let Some(dir) = plots {
                identify::write_plots(&dir, base.ipo_period_s, &fitted)?;
            }
            eprint!("{}", identify::summary(&document));
            outln!(
                "{}",
                serde_json::to_string_pretty(&document).expect("identification serialises")
            );
        }
        Command::Profile {
            command: ProfileCommand::Show,
        } => outln!(
            "{}",
            serde_json::to_string_pretty(&oga_engine::profile::MachineProfile::mikron_ucp710())
                .expect("profile serialises")
        ),
        Command::Profile {
            command: ProfileCommand::Merge { base, fits, name },
        } => {
            let base = offline::load_profile(&base)?;
            let fits = fits
                .iter()
                .map(|path| {
                    Identification::from_json(&offline::read_text(path)?).map_err(|e| {
                        WorkerError::File {
                            path: path.display().to_string(),
                            message: e.to_string(),
                        }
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
            outln!(
                "{}",
                serde_json::to_string_pretty(&merged).expect("profile serialises")
            );
        }
        Command::Stability { machine, json } => {
            let profile = load_profile_or_builtin(machine.as_deref())?;
            let report = offline::stability_report(&profile);
            if json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&report).expect("report serialises")
                );
            } else {
                out!("{report}");
            }
        }
        Command::Join {
            server,
            token,
            threads,
            name,
            spool,
            nice,
        } => {
            // First, so every thread the worker starts inherits it (Linux keeps a niceness per
            // thread).
            if nice > 0 {
                if let Err(e) = oga_worker::lower_priority(nice) {
                    eprintln!("oga-worker: cannot lower the priority to nice {nice}: {e}");
                }
            }
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()?;
            }
            let host = hostname();
            let name = name.unwrap_or_else(|| default_worker_name(&host));
            let spool =
                spool.unwrap_or_else(|| std::env::temp_dir().join("oga-worker-spool").join(&name));
            let options = oga_worker::join::JoinOptions {
                name,
                host,
                server,
                token: token.filter(|t| !t.is_empty()),
                poll: std::time::Duration::from_millis(250),
                spool,
            };
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst))
                .map_err(|e| WorkerError::File {
                    path: "signal handler".into(),
                    message: e.to_string(),
                })?;
            let account = oga_worker::join::join(&options, &stop)?;
            eprintln!(
                "oga-worker {}: accounting {}",
                options.name,
                serde_json::to_string(&account).expect("accounts serialise")
            );
        }
        Command::Run {
            job,
            program,
            threads,
            json,
            schedule,
            plots,
            linuxcnc,
            servo_period,
            joints,
        } => {
            let outputs = job::Outputs {
                schedule,
                plots,
                linuxcnc,
                servo_period_s: servo_period,
                joints: match joints {
                    Some(j) => oga_api::export::JointMap::parse(&j)?,
                    None => oga_api::export::JointMap::identity(),
                },
            };
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()?;
            }
            let (spec, profile) = offline::load_job(job.as_deref(), program.get())?;
            let bar = indicatif::ProgressBar::new(0);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} steps  {elapsed} (eta {eta})",
                )
                .expect("valid template"),
            );
            let outcome = oga_worker::on_pool(|| {
                job::run_job(&spec, profile, &mut |done, total| {
                    bar.set_length(total as u64);
                    bar.set_position(done as u64);
                })
            })?;
            bar.finish_and_clear();
            outcome.write(&outputs)?;
            if json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&outcome.report).expect("report serialises")
                );
            } else {
                outln!("{}", outcome.report);
            }
        }
        Command::Simulate {
            replay: Some(recorded),
            profile,
            gains,
            json,
            trace,
            ..
        } => {
            let profile = load_profile_or_builtin(profile.as_deref())?;
            let gains = identify::parse_gains(
                gains.as_deref().unwrap_or(""),
                profile.axes.map(|_, p| p.default_gains),
            )?;
            let recording = Recording::read(&recorded, profile.ipo_period_s)?;
            let replayed = identify::replay(&recording, &profile, &gains)?;
            if let Some(path) = trace {
                let file = create(&path)?;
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
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&report).expect("report serialises")
                );
            } else {
                outln!("machine {} replaying {}", profile.name, recorded.display());
                for r in &replayed {
                    outln!(
                        "axis {}: {}",
                        r.axis,
                        identify::residual_line(r.axis.name(), &r.residuals)
                    );
                }
            }
        }
        Command::Simulate {
            job,
            program,
            profile,
            schedule,
            json,
            trace,
            ..
        } => {
            let (mut spec, mut machine_profile) = offline::load_job(job.as_deref(), program.get())?;
            if let Some(path) = profile {
                machine_profile = offline::load_profile(&path)?;
                spec.machine = oga_api::MachineSpec::Profile(Box::new(machine_profile.clone()));
                machine_profile = spec.validate().map_err(|e| WorkerError::File {
                    path: path.display().to_string(),
                    message: e.to_string(),
                })?;
            }
            let doc = schedule
                .as_deref()
                .map(|path| {
                    Ok::<_, WorkerError>((
                        path.display().to_string(),
                        offline::load_schedule(path)?,
                    ))
                })
                .transpose()?;
            let (machine, run, gains, report) = offline::simulate(
                &spec,
                machine_profile,
                doc.as_ref().map(|(name, doc)| (name.as_str(), doc)),
            )?;
            if let Some(path) = trace {
                let file = create(&path)?;
                oga_worker::trace::write_trace(
                    &machine,
                    &run,
                    &gains,
                    std::io::BufWriter::new(file),
                )?;
            }
            if json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(&report).expect("report serialises")
                );
            } else {
                outln!("{report}");
            }
        }
    }
    Ok(())
}

fn load_profile_or_builtin(
    path: Option<&std::path::Path>,
) -> Result<oga_engine::profile::MachineProfile, WorkerError> {
    match path {
        Some(path) => offline::load_profile(path),
        None => Ok(oga_engine::profile::MachineProfile::mikron_ucp710()),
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

fn create(path: &std::path::Path) -> Result<std::fs::File, WorkerError> {
    std::fs::File::create(path).map_err(|e| WorkerError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// `--name`, checked as the server checks it.
fn worker_name(name: &str) -> Result<String, String> {
    match oga_api::wire::worker_name_problem(name) {
        None => Ok(name.to_string()),
        Some(problem) => Err(format!("a worker name {problem}")),
    }
}

/// `<host>-<pid>`, with what a worker name cannot hold replaced and the host cut to fit.
fn default_worker_name(host: &str) -> String {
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

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("oga-worker: error: {e}");
            ExitCode::from(2)
        }
    }
}

//! `oga-worker`: the OGA compute process. This file only parses the arguments and calls
//! [`oga_worker::commands`].

use clap::{Parser, Subcommand};
use oga_api::spec::JobSpec;
use oga_engine::program::ProgramFormat;
use oga_worker::WorkerError;
use oga_worker::{commands, job, offline};
use std::path::PathBuf;
use std::process::ExitCode;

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
        /// Write the series behind the plots (JSON, one value per sample: REF's and OGA's
        /// ε_C, the feeds, each axis's gains, velocity, current…) to this file.
        #[arg(long)]
        figures: Option<PathBuf>,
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
        /// Server URL, e.g. http://10.0.0.5:8080; or several servers on one database,
        /// comma-separated: when one cannot be reached the worker goes on with the next.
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
        #[arg(long, value_parser = commands::worker_name)]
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

/// Calls the subcommand's library function; returns what goes to standard output.
fn run(cli: Cli) -> Result<String, WorkerError> {
    match cli.command {
        Command::Example {
            example: Example::Wave { passes, format },
        } => commands::example(&offline::example_wave(passes as usize), "wave", &format),
        Command::Example {
            example: Example::Cone { passes, format },
        } => commands::example(&JobSpec::cone_example(passes as usize), "cone", &format),
        Command::Example {
            example:
                Example::Excitation {
                    axis,
                    stroke,
                    format,
                },
        } => commands::excitation(&axis, stroke, &format),
        Command::Identify {
            trace,
            axes,
            profile,
            gains,
            fit_smoothing,
            fit_velocity_loop,
            plots,
        } => commands::identify(commands::IdentifyArgs {
            trace,
            axes,
            profile,
            gains,
            options: oga_engine::identify::IdentifyOptions {
                smoothing: fit_smoothing,
                velocity_loop: fit_velocity_loop,
            },
            plots,
        }),
        Command::Profile {
            command: ProfileCommand::Show,
        } => Ok(commands::profile_show()),
        Command::Profile {
            command: ProfileCommand::Merge { base, fits, name },
        } => commands::profile_merge(&base, &fits, name),
        Command::Stability { machine, json } => commands::stability(machine.as_deref(), json),
        Command::Join {
            server,
            token,
            threads,
            name,
            spool,
            nice,
        } => commands::join(commands::JoinArgs {
            server,
            token,
            threads,
            name,
            spool,
            nice,
        }),
        Command::Run {
            job,
            program,
            threads,
            json,
            schedule,
            plots,
            figures,
            linuxcnc,
            servo_period,
            joints,
        } => {
            let outputs = job::Outputs {
                schedule,
                plots,
                figures,
                linuxcnc,
                servo_period_s: servo_period,
                joints: match joints {
                    Some(j) => oga_api::export::JointMap::parse(&j)?,
                    None => oga_api::export::JointMap::identity(),
                },
            };
            let bar = indicatif::ProgressBar::new(0);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} steps  {elapsed} (eta {eta})",
                )
                .expect("valid template"),
            );
            let text = commands::run(
                job.as_deref(),
                program.get(),
                threads,
                &outputs,
                json,
                &mut |done, total| {
                    bar.set_length(total as u64);
                    bar.set_position(done as u64);
                },
            );
            bar.finish_and_clear();
            text
        }
        Command::Simulate {
            replay: Some(recorded),
            profile,
            gains,
            json,
            trace,
            ..
        } => commands::replay(
            &recorded,
            profile.as_deref(),
            gains.as_deref(),
            json,
            trace.as_deref(),
        ),
        Command::Simulate {
            job,
            program,
            profile,
            schedule,
            json,
            trace,
            ..
        } => commands::simulate(
            job.as_deref(),
            program.get(),
            profile.as_deref(),
            schedule.as_deref(),
            json,
            trace.as_deref(),
        ),
    }
}

/// Writes to stdout; a closed pipe (`oga-worker … | head`) ends the command quietly instead of
/// panicking.
fn emit(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        result => result,
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()).and_then(|text| Ok(emit(&text)?)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("oga-worker: error: {e}");
            ExitCode::from(2)
        }
    }
}

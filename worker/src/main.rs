//! `oga-worker`: the OGA compute process.

use clap::{Parser, Subcommand};
use oga_engine::program::ProgramFormat;
use oga_worker::CliError;
use oga_worker::{job, offline};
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
        /// Worker name (host and process id by default).
        #[arg(long)]
        name: Option<String>,
        /// Directory where finished results wait until the server answers them
        /// (default: <temp dir>/oga-worker-spool/<name>).
        #[arg(long)]
        spool: Option<PathBuf>,
    },
    /// Plan a job's trajectory and simulate it with constant gains.
    Simulate {
        /// Job spec file (JSON); optional with --program.
        #[arg(required_unless_present = "program")]
        job: Option<PathBuf>,
        #[command(flatten)]
        program: ProgramArgs,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Write a per-sample CSV trace.
        #[arg(long)]
        trace: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum Example {
    /// The `wave` benchmark part (DESIGN §11).
    Wave {
        /// Number of zig-zag finishing passes.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=200))]
        passes: u32,
        /// What to print: the JSON job spec, or the tool path as an APT/CL or G-code program.
        #[arg(long, default_value = "json", value_parser = ["json", "apt", "gcode"])]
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

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Example {
            example: Example::Wave { passes, format },
        } => match ProgramFormat::from_name(&format) {
            None => {
                let spec = offline::example_wave(passes as usize);
                println!(
                    "{}",
                    serde_json::to_string_pretty(&spec).expect("spec serialises")
                );
            }
            Some(format) => print!(
                "{}",
                offline::example_wave_program(passes as usize, format)?
            ),
        },
        Command::Stability { machine, json } => {
            let profile = match machine {
                Some(path) => offline::load_profile(&path)?,
                None => oga_engine::profile::MachineProfile::mikron_ucp710(),
            };
            let report = offline::stability_report(&profile);
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report).expect("report serialises")
                );
            } else {
                print!("{report}");
            }
        }
        Command::Join {
            server,
            token,
            threads,
            name,
            spool,
        } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()?;
            }
            let host = hostname();
            let name = name.unwrap_or_else(|| format!("{host}-{}", std::process::id()));
            let spool = spool.unwrap_or_else(|| {
                std::env::temp_dir()
                    .join("oga-worker-spool")
                    .join(name.replace(['/', '\\'], "_"))
            });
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
                .map_err(|e| CliError::File {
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
            let outcome = job::run_job(&spec, profile, &mut |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })?;
            bar.finish_and_clear();
            outcome.write(&outputs)?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&outcome.report).expect("report serialises")
                );
            } else {
                println!("{}", outcome.report);
            }
        }
        Command::Simulate {
            job,
            program,
            json,
            trace,
        } => {
            let (spec, profile) = offline::load_job(job.as_deref(), program.get())?;
            let (machine, run, report) = offline::simulate(&spec, profile)?;
            if let Some(path) = trace {
                let file = create(&path)?;
                oga_worker::trace::write_trace(&machine, &run, std::io::BufWriter::new(file))?;
            }
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&report).expect("report serialises")
                );
            } else {
                println!("{report}");
            }
        }
    }
    Ok(())
}

fn hostname() -> String {
    std::env::var("HOSTNAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into())
}

fn create(path: &std::path::Path) -> Result<std::fs::File, CliError> {
    std::fs::File::create(path).map_err(|e| CliError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })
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

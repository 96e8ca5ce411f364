//! `oga-server`: the OGA job server.

use clap::{Parser, Subcommand};
use oga_engine::search::Case;
use oga_server::http::Tokens;
use oga_server::store::{Location, Policy, DEFAULT_POSTGRES_POOL};
use oga_server::{demo, Config};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "oga-server",
    version,
    about = "OGA job server: queue, leases, storage, HTTP API"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the API.
    Serve {
        /// Address to listen on; a non-loopback address needs both tokens.
        #[arg(long, default_value = "127.0.0.1:8080")]
        bind: SocketAddr,
        /// The store: a SQLite file (created if missing; a path or `sqlite:PATH`), or a
        /// PostgreSQL database (`postgres://user:password@host:port/database`) that several
        /// servers may share.
        #[arg(long, env = "OGA_DB", default_value = "oga.db", hide_env_values = true)]
        db: Location,
        /// Connections of this server to PostgreSQL (SQLite has one writer and four readers).
        #[arg(long, env = "OGA_DB_POOL", default_value_t = DEFAULT_POSTGRES_POOL)]
        db_pool: u32,
        /// Local `oga-worker` processes to start and keep running.
        #[arg(long, default_value_t = 0)]
        local_workers: usize,
        /// Threads per local worker (0: all cores).
        #[arg(long, default_value_t = 0)]
        worker_threads: usize,
        /// Bearer token of clients (submit, read, cancel).
        #[arg(long, env = "OGA_CLIENT_TOKEN", hide_env_values = true)]
        client_token: Option<String>,
        /// Bearer token of workers (lease endpoints).
        #[arg(long, env = "OGA_WORKER_TOKEN", hide_env_values = true)]
        worker_token: Option<String>,
        /// Bearer token of a metrics scraper (`/metrics` only; the client token works too).
        #[arg(long, env = "OGA_METRICS_TOKEN", hide_env_values = true)]
        metrics_token: Option<String>,
        /// Lease length in seconds; workers heartbeat four times per lease.
        #[arg(long, default_value_t = 30.0)]
        lease_secs: f64,
        /// Failed or expired attempts before a task fails its job.
        #[arg(long, default_value_t = 4)]
        max_failures: i64,
    },
    /// Run the reference part end to end on loopback and print REF vs OGA.
    Demo {
        #[arg(long, default_value_t = 1)]
        passes: usize,
        /// kp | kf | both
        #[arg(long, default_value = "both")]
        case: String,
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Database file (a fresh temporary one by default).
        #[arg(long)]
        db: Option<PathBuf>,
        /// Stop when the job is done instead of serving its pages until Ctrl-C.
        #[arg(long)]
        no_serve: bool,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("OGA_LOG")
                .unwrap_or_else(|_| "warn,oga_server=info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    oga_server::ignore_file_size_signal();
    let runtime = tokio::runtime::Runtime::new().expect("tokio runtime");
    let result = runtime.block_on(async {
        match cli.command {
            Command::Serve {
                bind,
                db,
                db_pool,
                local_workers,
                worker_threads,
                client_token,
                worker_token,
                metrics_token,
                lease_secs,
                max_failures,
            } => {
                let tokens = Tokens {
                    client: client_token.filter(|t| !t.is_empty()),
                    worker: worker_token.filter(|t| !t.is_empty()),
                    metrics: metrics_token.filter(|t| !t.is_empty()),
                };
                oga_server::check_exposure(&bind, &tokens)?;
                if !(lease_secs.is_finite() && (0.2..=3600.0).contains(&lease_secs)) {
                    return Err("--lease-secs must lie in 0.2 … 3600".to_string());
                }
                let listener = tokio::net::TcpListener::bind(bind)
                    .await
                    .map_err(|e| format!("{bind}: {e}"))?;
                println!(
                    "listening on http://{}",
                    listener.local_addr().map_err(|e| e.to_string())?
                );
                let config = Config {
                    db: db.with_pool(db_pool),
                    tokens,
                    policy: Policy {
                        lease_ms: (lease_secs * 1000.0) as i64,
                        max_failures: max_failures.max(1),
                        ..Policy::default()
                    },
                    local_workers,
                    worker_threads,
                };
                oga_server::serve(listener, config, oga_server::shutdown_signal()).await
            }
            Command::Demo {
                passes,
                case,
                workers,
                db,
                no_serve,
            } => {
                let case = match case.as_str() {
                    "kp" => Case::Kp,
                    "kf" => Case::Kf,
                    "both" => Case::Both,
                    other => return Err(format!("--case must be kp, kf or both, got {other}")),
                };
                demo::run(demo::DemoOptions {
                    passes: passes.clamp(1, 200),
                    case,
                    workers: workers.max(1),
                    db,
                    serve: !no_serve,
                })
                .await
                .map(|_| ())
            }
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("oga-server: error: {e}");
            ExitCode::from(2)
        }
    }
}

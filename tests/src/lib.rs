//! Helpers of the end-to-end tests: start the real binaries on loopback with a fresh database,
//! and talk to them (zero2prod's `spawn_app`, for processes).
//!
//! Every wait here is bounded in time; every server binds `127.0.0.1` with port 0.
//!
//! A test names its database by a file path. With `OGA_TEST_POSTGRES` set (a URL to a
//! throw-away PostgreSQL cluster, `.ci/postgres.sh`) that path names a database of the cluster
//! instead ([`store_location`]), so the same suite runs on both backends.

use oga_api::client::Client;
use oga_api::wire::{JobStatus, JobView};
use oga_server::store::Location;
use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Directory of the workspace's built binaries (the test executable lives in `deps/` below it).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .expect("target profile directory")
        .to_path_buf()
}

pub fn binary(name: &str) -> PathBuf {
    let path = bin_dir().join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} is missing: run the tests with `cargo test --workspace`",
        path.display()
    );
    path
}

/// The PostgreSQL cluster the tests run on (`OGA_TEST_POSTGRES`); `None`: SQLite files.
pub fn postgres_cluster() -> Option<String> {
    std::env::var("OGA_TEST_POSTGRES")
        .ok()
        .filter(|u| !u.is_empty())
}

/// Where a test's database `db` is: the SQLite file itself, or with [`postgres_cluster`] a
/// database of the cluster named after the file, made fresh at its first use in this process
/// (a server started again on the same file finds what the first one stored).
pub fn store_location(db: &Path) -> Location {
    static MADE: Mutex<BTreeSet<String>> = Mutex::new(BTreeSet::new());
    let Some(cluster) = postgres_cluster() else {
        return Location::Sqlite(db.to_path_buf());
    };
    let name = {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        db.hash(&mut h);
        format!("oga_e2e_{:016x}", h.finish())
    };
    let mut made = MADE.lock().unwrap();
    let location = if made.contains(&name) {
        let mut url = reqwest::Url::parse(&cluster).expect("OGA_TEST_POSTGRES is a URL");
        url.set_path(&name);
        url.as_str().parse().expect("a postgres URL")
    } else {
        tokio::runtime::Runtime::new()
            .unwrap()
            .block_on(oga_server::store::fresh_postgres_database(&cluster, &name))
            .expect("a fresh database on the OGA_TEST_POSTGRES cluster")
    };
    made.insert(name);
    location
}

/// `--db`'s argument for a test database (see [`store_location`]).
pub fn db_arg(db: &Path) -> std::ffi::OsString {
    match store_location(db) {
        Location::Sqlite(path) => path.into_os_string(),
        Location::Postgres { url, .. } => url.into(),
    }
}

/// A fresh temporary directory for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("oga-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Options of a test server.
#[derive(Clone, Debug)]
pub struct ServerOptions {
    pub lease_secs: f64,
    pub local_workers: usize,
    pub client_token: Option<String>,
    pub worker_token: Option<String>,
    pub max_failures: i64,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            lease_secs: 2.0,
            local_workers: 0,
            client_token: None,
            worker_token: None,
            max_failures: 4,
        }
    }
}

/// A running `oga-server serve`; killed (SIGKILL) when dropped.
pub struct TestServer {
    pub child: Child,
    pub url: String,
    pub db: PathBuf,
    pub options: ServerOptions,
}

impl TestServer {
    /// Starts a server on `db` (created if missing) and waits for its address.
    pub fn start(db: &Path, options: ServerOptions) -> TestServer {
        Self::start_on(db, "0", options)
    }

    /// Starts a server on a given loopback port ("0" for any).
    pub fn start_on(db: &Path, port: &str, options: ServerOptions) -> TestServer {
        let mut cmd = Command::new(binary("oga-server"));
        cmd.args(["serve", "--bind", &format!("127.0.0.1:{port}"), "--db"])
            .arg(db_arg(db))
            .env_remove("OGA_DB")
            .args(["--lease-secs", &options.lease_secs.to_string()])
            .args([
                "--local-workers",
                &options.local_workers.to_string(),
                "--worker-threads",
                "1",
            ])
            .args(["--max-failures", &options.max_failures.to_string()])
            .env_remove("OGA_CLIENT_TOKEN")
            .env_remove("OGA_WORKER_TOKEN")
            .stdout(Stdio::piped())
            .stderr(if std::env::var_os("TEST_LOG").is_some() {
                Stdio::inherit()
            } else {
                Stdio::null()
            });
        if let Some(t) = &options.client_token {
            cmd.args(["--client-token", t]);
        }
        if let Some(t) = &options.worker_token {
            cmd.args(["--worker-token", t]);
        }
        let mut child = cmd.spawn().expect("oga-server starts");
        let stdout = child.stdout.take().expect("piped stdout");
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("the server prints its address");
        let url = line
            .trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("unexpected first line: {line}"))
            .to_string();
        let server = TestServer {
            child,
            url,
            db: db.to_path_buf(),
            options,
        };
        server.wait_healthy();
        server
    }

    fn wait_healthy(&self) {
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if reqwest::blocking::get(format!("{}/healthz", self.url))
                .is_ok_and(|r| r.status().is_success())
            {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("the server did not become healthy");
    }

    pub fn client(&self) -> Client {
        Client::new(&self.url, self.options.client_token.clone())
    }

    pub fn worker_client(&self) -> Client {
        Client::new(&self.url, self.options.worker_token.clone())
    }

    /// `kill -9`.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A running `oga-worker join`; killed (SIGKILL) when dropped.
pub struct TestWorker {
    pub child: Child,
}

impl TestWorker {
    pub fn start(server: &TestServer, name: &str) -> TestWorker {
        Self::spawn(&[server], name, None)
    }

    /// A worker whose standard error goes to `log`.
    pub fn start_logged(server: &TestServer, name: &str, log: &Path) -> TestWorker {
        Self::spawn(&[server], name, Some(log))
    }

    /// A worker of several servers on one database (`--server a,b`), the first one first.
    pub fn start_on_servers(servers: &[&TestServer], name: &str, log: &Path) -> TestWorker {
        Self::spawn(servers, name, Some(log))
    }

    fn spawn(servers: &[&TestServer], name: &str, log: Option<&Path>) -> TestWorker {
        let server = servers[0];
        let urls: Vec<&str> = servers.iter().map(|s| s.url.as_str()).collect();
        let mut cmd = Command::new(binary("oga-worker"));
        cmd.args([
            "join",
            "--server",
            &urls.join(","),
            "--name",
            name,
            "--threads",
            "1",
        ])
        .stdout(Stdio::null())
        .stderr(match log {
            Some(path) => Stdio::from(std::fs::File::create(path).expect("the log file opens")),
            None if std::env::var_os("TEST_LOG").is_some() => Stdio::inherit(),
            None => Stdio::null(),
        });
        match &server.options.worker_token {
            Some(t) => cmd.env("OGA_WORKER_TOKEN", t),
            None => cmd.env_remove("OGA_WORKER_TOKEN"),
        };
        TestWorker {
            child: cmd.spawn().expect("oga-worker starts"),
        }
    }

    /// `kill -9`.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then wait (bounded) for the exit.
    pub fn terminate(&mut self) -> Option<std::process::ExitStatus> {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

impl Drop for TestWorker {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Polls a job until `done(view)` holds, for at most `timeout`.
pub fn wait_for(
    client: &Client,
    id: &str,
    timeout: Duration,
    done: impl Fn(&JobView) -> bool,
) -> JobView {
    let deadline = Instant::now() + timeout;
    loop {
        let view = client.job(id).expect("the job is readable");
        if done(&view) {
            return view;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting; job is {view:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits until the job is final.
pub fn wait_final(client: &Client, id: &str, timeout: Duration) -> JobView {
    wait_for(client, id, timeout, |v| v.status.is_final())
}

/// The `wave --passes 1` job with the paper's gains as reference (no calibration, so prepare is
/// quick) and the given case and segmentation.
pub fn wave_job(case: oga_engine::search::Case, segment_steps: usize) -> oga_api::spec::JobSpec {
    let mut spec = oga_api::spec::JobSpec::wave_example(1);
    spec.search.case = case;
    spec.search.segment_steps = segment_steps;
    // The axes `wave` moves, named: with their gains given the job calibrates nothing and
    // starts with its prepare task.
    use oga_engine::axis::Axis;
    spec.search.axes = Some(vec![Axis::Y, Axis::Z, Axis::A]);
    let g = |kp, kf| Some(oga_engine::axis::Gains { kp, kf });
    spec.reference_gains = Some(oga_api::spec::PartialAxes {
        x: None,
        y: g(1.2, 0.9),
        z: g(1.8, 0.8),
        a: g(1.0, 0.9),
        c: None,
    });
    spec
}

/// A job long enough to interrupt mid-segment: one segment of `both` with 7 levels per gain
/// (117 649 combinations per step) over a 40-sample horizon, restarting at `K*` so that
/// `prepare` runs no pre-pass search (the tests interrupt the segment, not the pre-pass), and
/// with the `paper` preset, so the segment is searched once.
pub fn long_job() -> oga_api::spec::JobSpec {
    let mut spec = wave_job(oga_engine::search::Case::Both, 100_000);
    spec.search.levels = vec![-3, -2, -1, 0, 1, 2, 3];
    spec.search.horizon = 40;
    spec.search.restart = oga_engine::search::Restart::Reference;
    spec.search.preset = oga_engine::search::Preset::Paper;
    spec
}

/// The schedule CSV `oga-worker run --schedule` writes for `spec`, as rows of f64.
pub fn offline_schedule(spec: &oga_api::spec::JobSpec, dir: &Path) -> Vec<Vec<f64>> {
    offline_run(spec, dir).0
}

/// [`offline_schedule`] and the report of the same `oga-worker run`.
pub fn offline_run(
    spec: &oga_api::spec::JobSpec,
    dir: &Path,
) -> (Vec<Vec<f64>>, oga_api::report::Report) {
    let job = dir.join("job.json");
    std::fs::write(&job, serde_json::to_string(spec).unwrap()).unwrap();
    let csv = dir.join("offline.csv");
    let out = Command::new(binary("oga-worker"))
        .arg("run")
        .arg(&job)
        .args(["--threads", "1", "--json", "--schedule"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = serde_json::from_slice(&out.stdout).expect("`run --json` prints the report");
    (parse_csv(&std::fs::read_to_string(csv).unwrap()), report)
}

/// Rows of a schedule CSV (comment and header lines skipped).
pub fn parse_csv(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("t_s"))
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect()
}

/// The served schedule as CSV rows.
pub fn served_schedule(server: &TestServer, id: &str) -> Vec<Vec<f64>> {
    let mut r = reqwest::blocking::Client::new()
        .get(format!("{}/v1/jobs/{id}/schedule", server.url))
        .header("accept", "text/csv");
    if let Some(t) = &server.options.client_token {
        r = r.bearer_auth(t);
    }
    let text = r.send().unwrap().text().unwrap();
    parse_csv(&text)
}

/// Whether two schedules are bit-identical.
pub fn same_bits(a: &[Vec<f64>], b: &[Vec<f64>]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
        })
}

/// Opens the server's database from the test (WAL allows a second process).
pub fn open_store(db: &Path) -> (tokio::runtime::Runtime, oga_server::store::Store) {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let store = rt
        .block_on(oga_server::store::Store::connect(
            &store_location(db),
            oga_server::store::Policy::default(),
        ))
        .unwrap();
    (rt, store)
}

/// Convenience: is this status final and done.
pub fn is_done(v: &JobView) -> bool {
    v.status == JobStatus::Done
}

//! The offline subcommands of `oga-worker`, run as a user would.

use oga_api::report::{Report, TrajectorySummary};
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

fn worker() -> Command {
    Command::new(env!("CARGO_BIN_EXE_oga-worker"))
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("oga-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn json_of(out: std::process::Output) -> Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn example_then_simulate_prints_the_contour_error_summary_and_a_trace() {
    let spec = worker()
        .args(["example", "wave", "--passes", "1"])
        .output()
        .unwrap();
    assert!(spec.status.success());
    let job = temp_file("wave1.json", &String::from_utf8(spec.stdout).unwrap());
    let trace = job.with_file_name("trace.csv");
    let out = worker()
        .arg("simulate")
        .arg(&job)
        .arg("--json")
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap();
    // reads JSON: `simulate --json` prints the worker's `SimulateReport`, which is no api/src
    // type and only serialises; its `trajectory` is `oga_api::report::TrajectorySummary`.
    let report = json_of(out);
    let mean = report["ref"]["mean_abs_um"].as_f64().unwrap();
    let max = report["ref"]["max_abs_um"].as_f64().unwrap();
    let rms = report["ref"]["rms_um"].as_f64().unwrap();
    assert!(mean > 0.0 && rms >= mean && max >= rms, "{report}");
    let trajectory = report["trajectory"].clone();
    let trajectory: TrajectorySummary = serde_json::from_value(trajectory).unwrap();
    let samples = trajectory.samples;
    let duration = trajectory.duration_s;
    assert!((duration - (samples - 1) as f64 * 0.006).abs() < 1e-9);
    assert_eq!(
        report["gains"]["y"]["kp"].as_f64(),
        Some(1.2),
        "paper gains by default"
    );

    let text = std::fs::read_to_string(&trace).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for column in [
        "t_s",
        "Y_set_mm",
        "Y_sim_mm",
        "Y_current_a",
        "A_set_rad",
        "cl_ref_x_mm",
        "cc_sim_z_mm",
        "eps_c_mm",
        "cutting",
    ] {
        assert!(header.contains(&column), "missing column {column}");
    }
    assert_eq!(lines.count(), samples);
}

#[test]
fn stability_json_gives_the_kp_bound_per_axis() {
    let report = json_of(worker().args(["stability", "--json"]).output().unwrap());
    // reads JSON: `stability --json` prints the worker's `StabilityReport`, no api/src type.
    let y = report["stability"]["y"]["kp_max"].as_f64().unwrap();
    assert!((y - 3.44).abs() < 0.03, "{y}");
    let text = worker().arg("stability").output().unwrap();
    assert!(String::from_utf8(text.stdout)
        .unwrap()
        .contains("stable KP bound"));
}

#[test]
fn stability_reads_a_toml_profile() {
    let mut profile = oga_engine::profile::MachineProfile::mikron_ucp710();
    profile.axes.y.inertia_kg_m2 *= 2.0;
    let path = temp_file("heavy.toml", &toml::to_string(&profile).unwrap());
    let report = json_of(
        worker()
            .arg("stability")
            .arg("--machine")
            .arg(&path)
            .arg("--json")
            .output()
            .unwrap(),
    );
    // reads JSON: `stability --json` prints the worker's `StabilityReport`, no api/src type.
    let y = report["stability"]["y"]["kp_max"].as_f64().unwrap();
    assert!(y < 3.3, "a heavier axis must have a lower bound, got {y}");
}

#[test]
fn a_bad_job_file_exits_non_zero_with_one_line_naming_the_problem() {
    let cases = [
        ("missing.json", None, "No such file"),
        ("garbage.json", Some("{not json"), "garbage.json"),
        (
            "unknown.json",
            Some(
                r#"{"machine":{"builtin":"mikron-ucp710"},"tool":{"torus_radius_mm":0,"tube_radius_mm":5},"trajectory":{"setpoints":{"samples":[[0,0,0,0,0],[0,1,0,0,0]]}},"search":{"horizon":0}}"#,
            ),
            "search.horizon",
        ),
    ];
    for (name, body, expected) in cases {
        let path = match body {
            Some(text) => temp_file(name, text),
            None => std::env::temp_dir().join("oga-does-not-exist").join(name),
        };
        let out = worker().arg("simulate").arg(&path).output().unwrap();
        assert!(!out.status.success(), "{name}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.trim_end().lines().count(), 1, "{name}: {err}");
        assert!(err.contains(expected), "{name}: {err}");
    }
}

fn stdout_of(args: &[&str]) -> String {
    let out = worker().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn simulate_reads_the_wave_as_apt_and_as_gcode_alike_within_the_path_tolerance() {
    let json = temp_file("wave-p.json", &stdout_of(&["example", "wave"]));
    let apt = temp_file(
        "wave.apt",
        &stdout_of(&["example", "wave", "--format", "apt"]),
    );
    let nc = temp_file(
        "wave.nc",
        &stdout_of(&["example", "wave", "--format", "gcode"]),
    );
    let simulate = |extra: &[&std::ffi::OsStr]| {
        let mut c = worker();
        c.args(["simulate", "--json"]).args(extra);
        json_of(c.output().unwrap())
    };
    let reference = simulate(&[json.as_os_str()]);
    // The JSON tool path goes through every point; a program is planned within the default
    // tolerance, as a CNC's look-ahead plans it.
    assert!(reference["trajectory"]["plan"]["tolerance"].is_null());
    // The APT program alone: the built-in machine and the program's CUTTER/.
    let from_apt = simulate(&["--program".as_ref(), apt.as_os_str()]);
    assert_eq!(
        from_apt["trajectory"]["plan"]["tolerance"]["position_mm"],
        0.01
    );
    // G-code carries no tool geometry: the job file gives it, the program the trajectory.
    let from_gcode = simulate(&[json.as_os_str(), "--program".as_ref(), nc.as_os_str()]);
    assert_eq!(
        from_gcode["trajectory"]["samples"],
        from_apt["trajectory"]["samples"]
    );
    let mean = |r: &serde_json::Value| r["ref"]["mean_abs_um"].as_f64().unwrap();
    assert!(
        (mean(&from_gcode) / mean(&from_apt) - 1.0).abs() < 1e-6,
        "APT {} µm, G-code {} µm",
        mean(&from_apt),
        mean(&from_gcode)
    );
    // Without a tool, G-code is refused and the message says what to give.
    let out = worker()
        .args(["simulate", "--program"])
        .arg(&nc)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tool"));
    // An unknown extension needs --format.
    let txt = temp_file("wave.txt", &std::fs::read_to_string(&apt).unwrap());
    let out = worker()
        .args(["simulate", "--program"])
        .arg(&txt)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--format"));
    let forced = worker()
        .args(["simulate", "--json", "--format", "apt", "--program"])
        .arg(&txt)
        .output()
        .unwrap();
    assert_eq!(json_of(forced)["ref"], from_apt["ref"]);
}

#[test]
fn simulate_with_the_schedule_of_run_reproduces_the_reports_oga_figures() {
    let spec = worker()
        .args(["example", "wave", "--passes", "1"])
        .output()
        .unwrap();
    let mut spec: Value = serde_json::from_slice(&spec.stdout).unwrap();
    spec["search"]["case"] = "kf".into();
    spec["reference_gains"] = serde_json::json!({
        "y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9}
    });
    let job = temp_file("replay-job.json", &spec.to_string());
    let csv = job.with_file_name("replay-schedule.csv");
    let figures = job.with_file_name("replay-figures.json");
    let report = json_of(
        worker()
            .arg("run")
            .arg(&job)
            .args(["--threads", "2", "--json", "--schedule"])
            .arg(&csv)
            .arg("--figures")
            .arg(&figures)
            .output()
            .unwrap(),
    );
    let report: Report = serde_json::from_value(report).unwrap();
    // The series behind the plots: one value a sample, whose cutting mean is the report's.
    let figures: oga_api::figures::Figures =
        serde_json::from_str(&std::fs::read_to_string(&figures).unwrap()).unwrap();
    assert_eq!(figures.eps_c_oga_um.len(), report.trajectory.samples);
    let cutting: Vec<f64> = figures
        .eps_c_oga_um
        .iter()
        .zip(&figures.cutting)
        .filter(|(_, &c)| c)
        .map(|(e, _)| f64::from(e.abs()))
        .collect();
    let mean = cutting.iter().sum::<f64>() / cutting.len() as f64;
    assert!(
        (mean - report.oga.mean_abs_um).abs() < 1e-4 * report.oga.mean_abs_um,
        "figures' OGA mean {mean} µm, the report's {} µm",
        report.oga.mean_abs_um
    );
    let simulate = |schedule: &std::path::Path| {
        worker()
            .arg("simulate")
            .arg(&job)
            .arg("--json")
            .arg("--schedule")
            .arg(schedule)
            .output()
            .unwrap()
    };
    // reads JSON: `simulate --json` prints the worker's `SimulateReport`, no api/src type.
    let replayed = json_of(simulate(&csv));
    let oga = &report.oga;
    for (field, value) in [
        ("mean_abs_um", oga.mean_abs_um),
        ("rms_um", oga.rms_um),
        ("max_abs_um", oga.max_abs_um),
        ("p95_abs_um", oga.p95_abs_um),
    ] {
        assert_eq!(
            replayed["schedule"][field], value,
            "{field}: replayed schedule vs report"
        );
    }
    assert_eq!(replayed["ref"]["mean_abs_um"], report.reference.mean_abs_um);

    // The same schedule as the API's JSON document reads the same.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines().skip(1);
    let axes: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .skip(2)
        .step_by(2)
        .map(|h| h.trim_start_matches("KP_").to_lowercase())
        .collect();
    let rows: Vec<Value> = lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let gains: Vec<[f64; 2]> = v[2..].chunks(2).map(|c| [c[0], c[1]]).collect();
            serde_json::json!({"t_s": v[0], "s_mm": v[1], "gains": gains})
        })
        .collect();
    let doc = serde_json::json!({
        "ipo_period_s": 0.006, "axes": axes, "kp_unit": "(m/min)/mm", "rows": rows
    });
    let json = temp_file("replay-schedule.json", &doc.to_string());
    assert_eq!(
        json_of(simulate(&json))["schedule"]["mean_abs_um"],
        report.oga.mean_abs_um
    );

    // A schedule of another job, or a gain outside its range, is refused and named.
    let short = temp_file(
        "replay-short.csv",
        &text[..text.trim_end().rfind('\n').unwrap()],
    );
    let out = simulate(&short);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("rows, but the job's trajectory has"), "{err}");
    let mut edited: Vec<String> = text.lines().map(String::from).collect();
    let mut row: Vec<String> = edited[7].split(',').map(String::from).collect();
    row[4] = "9.5".into(); // KP_Y
    edited[7] = row.join(",");
    let wild = temp_file("replay-wild.csv", &edited.join("\n"));
    let out = simulate(&wild);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("row 5, axis Y") && err.contains("9.5"),
        "{err}"
    );
}

/// The niceness of every thread of process `pid` (field 19 of `/proc/<pid>/task/<tid>/stat`).
#[cfg(target_os = "linux")]
fn thread_niceness(pid: u32) -> Vec<i32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("stat")).ok())
        .filter_map(|stat| {
            // After the command name in parentheses: state is field 3, nice field 19.
            let rest = &stat[stat.rfind(')')? + 2..];
            rest.split(' ').nth(16)?.parse().ok()
        })
        .collect()
}

#[cfg(target_os = "linux")]
#[test]
fn a_joined_worker_computes_at_the_niceness_it_is_given_on_every_thread() {
    // Port 9 on loopback refuses: the worker retries with backoff and never gets a task.
    let mut child = worker()
        .args([
            "join",
            "--server",
            "http://127.0.0.1:9",
            "--threads",
            "1",
            "--nice",
            "7",
        ])
        .args(["--name", "nice-test"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let mut seen = Vec::new();
    while std::time::Instant::now() < deadline {
        seen = thread_niceness(child.id());
        if seen.len() >= 2 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(seen.len() >= 2, "the main thread and rayon's: {seen:?}");
    // Never below what it inherited (a test runner may itself run nicer than 7).
    let inherited = thread_niceness(std::process::id())
        .into_iter()
        .max()
        .unwrap_or(0);
    let expected = inherited.max(7);
    assert!(
        seen.iter().all(|&n| n == expected),
        "{seen:?}, expected {expected}"
    );
}

#[test]
fn a_niceness_beyond_19_is_refused() {
    let out = worker()
        .args(["join", "--server", "http://127.0.0.1:9", "--nice", "20"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--nice"));
}

/// Answers every request on a loopback port with `status` and the problem `body`, for up to
/// `answers` requests, after closing the first `unanswered` connections without an answer;
/// returns the address and the request bodies seen.
fn fake_server(
    status: &'static str,
    body: &'static str,
    unanswered: usize,
    answers: usize,
) -> (String, std::sync::mpsc::Receiver<String>) {
    use std::io::{BufRead, BufReader, Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = format!("http://{}", listener.local_addr().unwrap());
    let (seen, bodies) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for (n, stream) in listener.incoming().take(unanswered + answers).enumerate() {
            let Ok(mut stream) = stream else { continue };
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            let mut length = 0;
            let mut line = String::new();
            while reader.read_line(&mut line).is_ok_and(|n| n > 0) && line != "\r\n" {
                let lower = line.to_ascii_lowercase();
                if let Some(v) = lower.strip_prefix("content-length:") {
                    length = v.trim().parse().unwrap_or(0);
                }
                line.clear();
            }
            let mut request = vec![0; length];
            let _ = reader.read_exact(&mut request);
            let _ = seen.send(String::from_utf8_lossy(&request).into_owned());
            if n < unanswered {
                continue;
            }
            let _ = write!(
                stream,
                "HTTP/1.1 {status}\r\ncontent-type: application/problem+json\r\n\
                 content-length: {}\r\nconnection: close\r\n\r\n{body}",
                body.len()
            );
        }
    });
    (address, bodies)
}

/// Runs `oga-worker join` against `server` until it exits (at most 20 s); its status and
/// standard error.
fn join_until_it_exits(server: &str, name: &str) -> (std::process::ExitStatus, String) {
    let mut child = worker()
        .args(["join", "--server", server, "--threads", "1", "--nice", "0"])
        .args(["--name", name])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("the worker {name} did not stop");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    (status, stderr)
}

#[test]
fn a_worker_refused_for_its_protocol_stops_and_says_why() {
    let (server, bodies) = fake_server(
        "422 Unprocessable Entity",
        r#"{"type":"https://oga.example/problems/invalid-field","title":"invalid field","status":422,"detail":"protocol: this server leases work to workers of protocol 2, the worker speaks 1: run the oga-worker of the server's version","field":"protocol"}"#,
        0,
        20,
    );
    let (status, stderr) = join_until_it_exits(&server, "protocol-test");
    assert!(!status.success());
    assert!(stderr.contains("protocol 2"), "{stderr}");
    let claim: Value = serde_json::from_str(&bodies.recv().unwrap()).unwrap();
    assert_eq!(claim["protocol"], oga_api::wire::WORKER_PROTOCOL);
    assert_eq!(bodies.try_iter().count(), 0, "one claim, no retries");
}

#[test]
fn a_claim_without_an_answer_is_sent_again_under_the_same_key() {
    // The first claim's connection closes unanswered (a server killed after it granted the
    // lease); the second is refused for its protocol, which ends the worker.
    let (server, bodies) = fake_server(
        "422 Unprocessable Entity",
        r#"{"type":"https://oga.example/problems/invalid-field","title":"invalid field","status":422,"detail":"protocol: another protocol","field":"protocol"}"#,
        1,
        20,
    );
    join_until_it_exits(&server, "claim-key-test");
    let claims: Vec<Value> = bodies
        .try_iter()
        .map(|b| serde_json::from_str(&b).unwrap())
        .collect();
    assert_eq!(claims.len(), 2, "{claims:?}");
    assert!(claims[0]["claim_key"].is_string(), "{claims:?}");
    assert_eq!(claims[0]["claim_key"], claims[1]["claim_key"]);
}

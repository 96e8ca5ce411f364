//! Machine identification through the CLI, as a user runs it: record (here: simulate) a trace,
//! `identify`, `profile merge`, `simulate --replay`.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn worker() -> Command {
    Command::new(env!("CARGO_BIN_EXE_oga-worker"))
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("oga-identify-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(out: Output) -> String {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn stderr_of_failure(out: Output) -> String {
    assert!(
        !out.status.success(),
        "succeeded: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stderr).unwrap()
}

fn write(path: &Path, text: &str) -> PathBuf {
    std::fs::write(path, text).unwrap();
    path.to_path_buf()
}

#[test]
fn identify_recovers_a_simulated_machine_and_its_merged_profile_replays_the_trace() {
    let d = dir("round-trip");
    let base = write(
        &d.join("base.json"),
        &ok(worker().args(["profile", "show"]).output().unwrap()),
    );
    let mut truth: Value = serde_json::from_str(&std::fs::read_to_string(&base).unwrap()).unwrap();
    truth["name"] = "truth".into();
    let y = &mut truth["axes"]["y"];
    y["inertia_kg_m2"] = (0.0105 * 1.2).into();
    y["coulomb_nm"] = 0.84.into();
    y["load_torque_nm"] = 0.5.into();
    // The heavier drive is stable-admissible only up to KP ≈ 3.13.
    y["kp_range"] = serde_json::json!([0.9, 3.1]);
    let truth_path = write(&d.join("truth.json"), &truth.to_string());

    let job = ok(worker()
        .args(["example", "excitation", "--axis", "y", "--format", "json"])
        .output()
        .unwrap());
    let job = write(&d.join("excitation.json"), &job);
    let trace = d.join("trace.csv");
    ok(worker()
        .arg("simulate")
        .arg(&job)
        .arg("--profile")
        .arg(&truth_path)
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap());

    let plots = d.join("plots");
    let fit = ok(worker()
        .arg("identify")
        .arg(&trace)
        .args(["--axis", "y", "--plots"])
        .arg(&plots)
        .output()
        .unwrap());
    let fit_path = write(&d.join("fit.json"), &fit);
    let fit: Value = serde_json::from_str(&fit).unwrap();
    for e in fit["axes"]["y"]["estimates"].as_array().unwrap() {
        let field = e["parameter"].as_str().unwrap();
        let (got, want) = (
            e["value"].as_f64().unwrap(),
            truth["axes"]["y"][field].as_f64().unwrap(),
        );
        assert!(
            (got - want).abs() <= 1e-3 * want.abs().max(1e-2),
            "{field}: {got} vs {want}"
        );
        let ci = e["ci95"]
            .as_array()
            .expect("every parameter has an interval");
        assert!(ci[0].as_f64().unwrap() <= got && got <= ci[1].as_f64().unwrap());
    }
    assert!(std::fs::read_to_string(plots.join("identify-y.svg"))
        .unwrap()
        .contains("<svg"));

    let merged = ok(worker()
        .args(["profile", "merge"])
        .arg(&base)
        .arg(&fit_path)
        .args(["--name", "fitted"])
        .output()
        .unwrap());
    let merged_path = write(&d.join("fitted.json"), &merged);
    let merged: Value = serde_json::from_str(&merged).unwrap();
    assert_eq!(merged["name"], "fitted");
    assert_eq!(
        merged["axes"]["z"], truth["axes"]["z"],
        "unfitted axes keep the base"
    );
    ok(worker()
        .args(["stability", "--machine"])
        .arg(&merged_path)
        .output()
        .unwrap());

    // The merged profile replays the recording with the very residual identify reported.
    let replay: Value = serde_json::from_str(&ok(worker()
        .args(["simulate", "--json", "--replay"])
        .arg(&trace)
        .arg("--profile")
        .arg(&merged_path)
        .output()
        .unwrap()))
    .unwrap();
    let reported = &fit["axes"]["y"]["residuals"];
    assert_eq!(replay["residuals"]["y"], *reported);
    let r = reported["rms_position"].as_f64().unwrap();
    assert!(
        r < 1e-6 * reported["rms_tracking_error"].as_f64().unwrap(),
        "{reported}"
    );
}

/// A recorded trace of Y at 6 ms with `rows` rows: 20 at rest, then a `1 − cos` move.
fn good_trace(rows: usize) -> String {
    let mut s = String::from("t_s,y_set_mm,y_pos_mm,y_current_a\n");
    for k in 0..rows {
        let phase = (k as f64 - 20.0).max(0.0);
        let set = 5.0 * (1.0 - (phase * 0.02).cos());
        let pos = 5.0 * (1.0 - ((phase - 0.5).max(0.0) * 0.02).cos());
        s += &format!("{:.3},{set},{pos},0.1\n", k as f64 * 0.006);
    }
    s
}

#[test]
fn bad_traces_are_refused_naming_the_line_and_the_column() {
    let d = dir("bad");
    let good = good_trace(300);
    let lines: Vec<&str> = good.lines().collect();
    let edit = |line: usize, text: Option<&str>| {
        let mut l = lines.clone();
        match text {
            Some(t) => l[line - 1] = t,
            None => drop(l.remove(line - 1)),
        }
        l.join("\n")
    };
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "no time",
            good.replace("t_s,", "time,"),
            &["no time column", "t_s"],
        ),
        (
            "backwards",
            edit(4, Some("0.006,0,0,0")),
            &["line 4", "t_s", "does not increase"],
        ),
        ("gap", edit(5, None), &["line 5", "gap"]),
        (
            "text",
            edit(3, Some("0.006,0,abc,0")),
            &["line 3", "y_pos_mm", "abc"],
        ),
        (
            "nan",
            edit(3, Some("0.006,0,NaN,0")),
            &["line 3", "y_pos_mm", "finite"],
        ),
        (
            "unit",
            good.replace("y_set_mm", "y_set_furlong"),
            &["y_set_furlong", "unit"],
        ),
        (
            "current unit",
            good.replace("y_current_a", "y_current_ma"),
            &["y_current_ma", "A"],
        ),
        (
            "no position",
            good.replace("y_pos_mm", "y_other"),
            &["setpoint column but no measured"],
        ),
        ("short", good_trace(40), &["at least 200"]),
        ("semicolons", good.replace(',', ";"), &["no time column"]),
    ];
    let mut wrong_units = String::from("t_s,y_set_mm,y_pos_mm\n");
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        let pos: f64 = f[2].parse().unwrap();
        wrong_units += &format!("{},{},{}\n", f[0], f[1], pos * 1000.0);
    }
    let mut slow = String::from("t_s,y_set_mm,y_pos_mm\n");
    for (k, l) in lines[1..].iter().enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        slow += &format!("{:.3},{},{}\n", k as f64 * 0.004, f[1], f[2]);
    }
    let more: Vec<(&str, String, &[&str])> = vec![
        (
            "wrong units",
            wrong_units,
            &["moves 1000.", "y_set_mm", "unit"],
        ),
        ("period", slow, &["0.004", "does not divide"]),
    ];
    for (name, text, expected) in cases.into_iter().chain(more) {
        let path = write(&d.join(format!("{}.csv", name.replace(' ', "-"))), &text);
        let err = stderr_of_failure(
            worker()
                .arg("identify")
                .arg(&path)
                .args(["--axis", "y"])
                .output()
                .unwrap(),
        );
        for e in expected {
            assert!(err.contains(e), "{name}: `{e}` missing from: {err}");
        }
    }
    let path = write(&d.join("good.csv"), &good);
    let err = stderr_of_failure(
        worker()
            .arg("identify")
            .arg(&path)
            .args(["--axis", "z"])
            .output()
            .unwrap(),
    );
    assert!(err.contains("no columns for axis Z"), "{err}");
}

#[test]
fn profile_merge_refuses_a_fit_that_breaks_the_profile_and_names_the_field() {
    let d = dir("merge");
    let base = write(
        &d.join("base.json"),
        &ok(worker().args(["profile", "show"]).output().unwrap()),
    );
    let fit = |estimate: &str| {
        format!(
            r#"{{"base": "mikron-ucp710", "trace": "t.csv", "axes": {{"z": {{
                "estimates": [{estimate}],
                "residuals": {{"rms_position": 0.0, "rms_tracking_error": 0.1,
                               "rms_current_a": null, "rms_measured_current_a": null}},
                "samples": 1000, "iterations": 5, "start": "base profile", "warnings": []}}}}}}"#
        )
    };
    let heavy = write(
        &d.join("heavy.json"),
        &fit(
            r#"{"parameter": "load_torque_nm", "value": 100.0, "std_error": 0.1, "ci95": [99.8, 100.2], "initial": 5.2}"#,
        ),
    );
    let err = stderr_of_failure(
        worker()
            .args(["profile", "merge"])
            .arg(&base)
            .arg(&heavy)
            .output()
            .unwrap(),
    );
    assert!(err.contains("load_torque_nm"), "{err}");
    let unknown = write(
        &d.join("unknown.json"),
        &fit(
            r#"{"parameter": "load_torque_nm", "value": 1.0, "std_error": 0.1, "ci95": null, "initial": 5.2, "colour": 1}"#,
        ),
    );
    let err = stderr_of_failure(
        worker()
            .args(["profile", "merge"])
            .arg(&base)
            .arg(&unknown)
            .output()
            .unwrap(),
    );
    assert!(err.contains("colour") && err.contains("estimates"), "{err}");
}

//! The web pages and the schedule exports, with the real server and workers on loopback.

use oga_api::export::{read_halstreamer, JointMap};
use oga_api::report::Report;
use oga_api::wire::{ClaimRequest, Fail, JobStatus, ScheduleDoc, WORKER_PROTOCOL};
use oga_e2e::*;
use oga_engine::axis::Axis;
use oga_engine::search::{Case, EvaluatorKind};
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

const MINUTE: Duration = Duration::from_secs(60);

/// A server with two workers and a finished `wave --passes 1`, case `kf`, job.
fn finished_job(name: &str, options: ServerOptions) -> (TestServer, Vec<TestWorker>, String) {
    let dir = temp_dir(name);
    let server = TestServer::start(&dir.join("oga.db"), options);
    let workers = vec![
        TestWorker::start(&server, "w1"),
        TestWorker::start(&server, "w2"),
    ];
    let spec = serde_json::to_string(&wave_job(Case::Kf, 300)).unwrap();
    let job = server.client().submit_json(&spec, None).unwrap();
    let done = wait_final(&server.client(), &job.id, 2 * MINUTE);
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    // Prepare, three segments, the reference and the verify at least: every one done.
    let tasks = done.phase_tasks;
    assert!(tasks.done == tasks.total && tasks.total >= 6, "{tasks:?}");
    (server, workers, job.id)
}

fn get(server: &TestServer, path: &str) -> reqwest::blocking::Response {
    let mut r = reqwest::blocking::Client::new().get(format!("{}{path}", server.url));
    if let Some(t) = &server.options.client_token {
        r = r.bearer_auth(t);
    }
    r.send().unwrap()
}

fn text(server: &TestServer, path: &str) -> String {
    let r = get(server, path);
    assert!(r.status().is_success(), "{path}: {}", r.status());
    r.text().unwrap()
}

/// The element with `id` (up to its closing tag `end`).
fn element<'a>(html: &'a str, id: &str, end: &str) -> &'a str {
    let start = html
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("no element {id}"));
    let len = html[start..].find(end).expect("closed");
    &html[start..start + len]
}

/// The text content of the cell with `id`.
fn cell<'a>(html: &'a str, id: &str) -> &'a str {
    let e = element(html, id, "</td>");
    &e[e.find('>').unwrap() + 1..]
}

const PLOTS: [&str; 4] = ["contour-error", "histogram", "feed", "gain-schedule"];
const AXIS_PLOTS: [&str; 3] = ["gains", "kinematics", "current"];

#[test]
fn the_queue_page_lists_a_submitted_job_with_its_progress() {
    let dir = temp_dir("queue-page");
    let options = ServerOptions {
        client_token: Some("client-secret".into()),
        worker_token: Some("worker-secret".into()),
        ..ServerOptions::default()
    };
    let server = TestServer::start(&dir.join("oga.db"), options);
    let mut spec = wave_job(Case::Kf, 300);
    spec.name = Some("bracket <rev B>".into());
    let job = server
        .client()
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    // A browser sends no bearer header: the page takes the token in the query.
    let anonymous = reqwest::blocking::get(format!("{}/", server.url)).unwrap();
    assert_eq!(anonymous.status().as_u16(), 401);
    let page = reqwest::blocking::get(format!("{}/?token=client-secret", server.url))
        .unwrap()
        .text()
        .unwrap();
    let row_start = page
        .find(&format!("data-job=\"{}\"", job.id))
        .expect("the job is listed");
    let row = &page[row_start..row_start + page[row_start..].find("</tr>").unwrap()];
    assert!(
        row.contains("bracket &lt;rev B&gt;"),
        "the name is escaped: {row}"
    );
    assert!(row.contains("queued"), "{row}");
    assert!(row.contains("<progress value=\"0\""), "{row}");
    assert!(row.contains("0 / 0 steps"), "{row}");
    // Its gains given, the job calibrates nothing: its one task so far is the prepare task.
    assert!(row.contains("prepare: 0 of 1 tasks done"), "{row}");
    let view = server.client().job(&job.id).unwrap();
    assert_eq!((view.phase_tasks.done, view.phase_tasks.total), (0, 1));
    assert!(
        row.contains(&format!("/jobs/{}?token=client-secret", job.id)),
        "links carry the token: {row}"
    );
    assert!(
        page.contains("http-equiv=\"refresh\""),
        "a moving queue refreshes itself"
    );
    let job_page = reqwest::blocking::get(format!(
        "{}/jobs/{}?token=client-secret",
        server.url, job.id
    ))
    .unwrap();
    assert_eq!(job_page.status().as_u16(), 200);

    // A worker that fails a task: the failure and its error are listed (escaped).
    let lease = server
        .worker_client()
        .claim(&ClaimRequest {
            worker: "flaky".into(),
            host: "cell-3".into(),
            protocol: WORKER_PROTOCOL,
            claim_key: None,
        })
        .unwrap()
        .expect("the prepare task");
    server
        .worker_client()
        .fail(
            &lease.token,
            &Fail {
                attempt: lease.attempt,
                error: "spindle <overheated>".into(),
                retryable: true,
            },
        )
        .unwrap();
    let page = reqwest::blocking::get(format!("{}/?token=client-secret", server.url))
        .unwrap()
        .text()
        .unwrap();
    let failures = element(&page, "failures", "</table>");
    assert!(
        failures.contains("spindle &lt;overheated&gt;"),
        "{failures}"
    );
    assert!(failures.contains("prepare"), "{failures}");
    assert!(element(&page, "workers", "</table>").contains("cell-3"));

    // Once a worker has run it, the same row shows the steps, REF and OGA.
    let _w = TestWorker::start(&server, "w1");
    let done = wait_final(&server.client(), &job.id, 2 * MINUTE);
    assert_eq!(done.status, JobStatus::Done);
    let page = reqwest::blocking::get(format!("{}/?token=client-secret", server.url))
        .unwrap()
        .text()
        .unwrap();
    let row_start = page.find(&format!("data-job=\"{}\"", job.id)).unwrap();
    let row = &page[row_start..row_start + page[row_start..].find("</tr>").unwrap()];
    let steps = done.progress.steps_total;
    assert!(row.contains(&format!("{steps} / {steps} steps")), "{row}");
    assert!(
        row.contains(&format!("{:.3}", done.ref_mean_abs_um.unwrap())),
        "{row}"
    );
    assert!(
        row.contains(&format!("{:.3}", done.oga_mean_abs_um.unwrap())),
        "{row}"
    );
    assert!(element(&page, "workers", "</table>").contains("w1"));
    // The job page's download links carry the token and work in a browser.
    let job_page = reqwest::blocking::get(format!(
        "{}/jobs/{}?token=client-secret",
        server.url, job.id
    ))
    .unwrap()
    .text()
    .unwrap();
    for link in [
        "schedule?token=client-secret&amp;format=csv",
        "report?token=client-secret",
    ] {
        assert!(job_page.contains(link), "{link}");
        let url = format!(
            "{}/v1/jobs/{}/{}",
            server.url,
            job.id,
            link.replace("&amp;", "&")
        );
        let r = reqwest::blocking::get(url).unwrap();
        assert_eq!(r.status().as_u16(), 200, "{link}");
    }
}

#[test]
fn the_job_page_shows_every_plot_and_the_numbers_of_the_report() {
    let (server, _workers, id) = finished_job("job-page", ServerOptions::default());
    let html = text(&server, &format!("/jobs/{id}"));
    let wire: serde_json::Value = server.client().report(&id).unwrap();
    let report: Report = serde_json::from_value(wire.clone()).unwrap();
    for side in ["ref", "oga"] {
        for m in oga_server::http::pages::CONTOUR_METRICS {
            // reads JSON: the cells are named by the server's list of metric names, which must
            // be the report's own wire keys; typed fields would not check those names.
            let expected = format!("{:.3}", wire[side][m].as_f64().unwrap());
            assert_eq!(cell(&html, &format!("{side}.{m}")), expected, "{side}.{m}");
        }
    }
    let improvement = report.oga.improvement_pct;
    assert_eq!(
        cell(&html, "oga.improvement_pct"),
        format!("{improvement:.2} %")
    );
    let dense = report.dense.as_ref().expect("dense metrics");
    assert_eq!(
        cell(&html, "dense.improvement_pct"),
        format!("{:.2} %", dense.improvement_pct)
    );
    for (side, summary) in [("ref", &dense.reference), ("oga", &dense.oga)] {
        let metrics = [
            ("mean_abs_um", summary.mean_abs_um),
            ("rms_um", summary.rms_um),
            ("max_abs_um", summary.max_abs_um),
            ("p95_abs_um", summary.p95_abs_um),
        ];
        for (m, value) in metrics {
            let expected = format!("{value:.3}");
            assert_eq!(
                cell(&html, &format!("dense.{side}.{m}")),
                expected,
                "dense.{side}.{m}"
            );
        }
    }
    let robustness = report.robustness.as_ref().expect("robustness");
    let cases = &robustness.cases;
    assert_eq!(cases.len(), 12);
    for (i, c) in cases.iter().enumerate() {
        assert_eq!(
            cell(&html, &format!("robustness.cases[{i}].improvement_pct")),
            format!("{:.2} %", c.improvement_pct)
        );
        assert!(html.contains(c.label.as_str()), "{:?}", c.label);
    }
    // The held-out models come first: what to expect on the machine.
    let held_out = report.held_out.as_ref().expect("held-out figures");
    for (i, c) in held_out.cases.iter().enumerate() {
        assert_eq!(
            cell(&html, &format!("held_out.cases[{i}].improvement_pct")),
            format!("{:.2} %", c.improvement_pct)
        );
        let floor = c.floor_um.expect("a floor per model");
        assert_eq!(
            cell(&html, &format!("held_out.cases[{i}].floor_um")),
            format!("{floor:.3}")
        );
    }
    // On this job the worst held-out model is the lost motion, whose floor limits it.
    let ceiling = held_out
        .worst_case()
        .and_then(|c| c.ceiling_pct())
        .expect("a ceiling on the worst model");
    let said = format!("perfect tracking would show {ceiling:.2} % there");
    assert!(element(&html, "held-out", "</p>").contains(&said), "{said}");
    let possible = held_out
        .worst_share_of_possible
        .as_ref()
        .expect("floors known");
    let e = element(&html, "held_out.worst_share_of_possible.share", "</span>");
    assert_eq!(
        &e[e.find('>').unwrap() + 1..],
        format!("{:.0} %", 100.0 * possible.share)
    );
    let first = |needle: &str| html.find(needle).unwrap_or_else(|| panic!("{needle}"));
    assert!(first("id=\"held-out\"") < first("<h2>REF vs OGA</h2>"));
    assert_eq!(cell(&html, "oga.violations"), "0");
    assert_eq!(cell(&html, "search.evaluator"), "separable (exact)");
    // A JSON tool path goes through every point; its rests are its blocks'.
    assert!(
        cell(&html, "trajectory.plan.deviation").contains("by construction"),
        "{}",
        cell(&html, "trajectory.plan.deviation")
    );
    let plan = report.trajectory.plan.as_ref().expect("a plan");
    let total: usize = plan.stops.values().sum();
    assert!(
        cell(&html, "trajectory.plan.stops").starts_with(&format!("{total} (")),
        "{}",
        cell(&html, "trajectory.plan.stops")
    );
    assert!(cell(&html, "trajectory.plan.time").contains("programmed"));
    let pieces = &report.segments.per_segment;
    assert_eq!(
        cell(&html, "segments.count"),
        format!("{} ({} pieces)", report.segments.count, pieces.len())
    );
    let preset = cell(&html, "search.preset");
    assert!(preset.starts_with(report.search.preset.name()), "{preset}");
    let tuned: Vec<String> = report
        .search
        .tuned_axes
        .iter()
        .map(|a| a.name().to_owned())
        .collect();
    assert_eq!(tuned, ["y", "z", "a"]);
    let mut names: Vec<String> = PLOTS.iter().map(|p| p.to_string()).collect();
    for a in &tuned {
        names.extend(AXIS_PLOTS.iter().map(|p| format!("{p}-{a}")));
    }
    for name in names {
        let figure = element(&html, &format!("plot-{name}"), "</figure>");
        let title = figure
            .split("aria-label=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .unwrap();
        let svg = &figure[figure.find("<svg").expect("an SVG")..];
        assert!(svg.len() > 5_000, "{name}: {} bytes", svg.len());
        assert!(
            svg.contains("<polyline") || svg.contains("<rect"),
            "{name} draws nothing"
        );
        assert!(
            svg.contains(title),
            "{name}: the SVG carries its title {title:?}"
        );
        assert!(
            svg.contains("(s)") || svg.contains("(mm)") || svg.contains("(µm)"),
            "{name}: axis units"
        );
    }
}

#[test]
fn served_exports_read_back_to_the_served_schedule() {
    let (server, _workers, id) = finished_job("exports", ServerOptions::default());
    let base = format!("/v1/jobs/{id}/schedule");
    let doc: ScheduleDoc = serde_json::from_str(&text(&server, &base)).unwrap();
    let csv = text(&server, &format!("{base}?format=csv"));
    assert_eq!(ScheduleDoc::from_csv(&csv).unwrap(), doc);

    let map = JointMap::parse("y=1,z=2,a=3").unwrap();
    let stream = text(
        &server,
        &format!("{base}?format=halstreamer&servo_period_s=0.002&joints=y=1,z=2,a=3"),
    );
    let back = read_halstreamer(&stream, 0.002, &map, &doc).unwrap();
    for (k, (a, b)) in back.rows.iter().zip(&doc.rows).enumerate().skip(1) {
        for (n, axis) in back.axes.iter().enumerate() {
            let column = doc.axes.iter().position(|x| x == axis).unwrap();
            assert!(
                (a.gains[n][0] - b.gains[column][0]).abs() < 1e-12,
                "sample {k}"
            );
            assert_eq!(a.gains[n][1], b.gains[column][1], "sample {k}");
        }
    }
    let hal = text(&server, &format!("{base}?format=hal&joints=y=1,z=2,a=3"));
    assert!(
        hal.contains("net oga-z-ff1 streamer.0.pin.3 => pid.2.FF1"),
        "{hal}"
    );

    for (query, field) in [
        ("format=xml", "format"),
        ("format=halstreamer&joints=q=1", "joints"),
        ("format=halstreamer&servo_period_s=1", "servo_period_s"),
        ("colour=red", "colour"),
    ] {
        let r = get(&server, &format!("{base}?{query}"));
        let status = r.status().as_u16();
        let problem: serde_json::Value = r.json().unwrap();
        assert!((400..500).contains(&status), "{query}: {status}");
        assert_eq!(problem["field"], field, "{query}: {problem}");
    }
}

/// Whether the browser test can run here: node, the installed playwright-core, Chromium.
fn browser_tools() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("browser");
    let node = Command::new("node").arg("--version").output().is_ok();
    let chromium = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    let ready = node
        && dir.join("node_modules/playwright-core").exists()
        && std::path::Path::new(&chromium).exists();
    ready.then_some(dir)
}

#[test]
fn headless_chromium_renders_every_plot_of_the_job_page() {
    let Some(dir) = browser_tools() else {
        // `.ci/run` installs the tools and sets OGA_BROWSER_TEST=1, so CI never skips this.
        assert!(
            std::env::var("OGA_BROWSER_TEST").is_err(),
            "OGA_BROWSER_TEST is set but node, tests/browser/node_modules or chromium is missing"
        );
        eprintln!("skipped: needs node, `npm install --prefix tests/browser` and chromium");
        return;
    };
    let (server, _workers, id) = finished_job("browser", ServerOptions::default());
    let shots = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/browser");
    std::fs::create_dir_all(&shots).unwrap();
    let png = shots.join("job-page.png");
    let out = Command::new("node")
        .arg(dir.join("check.mjs"))
        .arg(format!("{}/jobs/{id}", server.url))
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let result: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(result["errors"], serde_json::json!([]), "console errors");
    let plots = result["plots"].as_array().unwrap();
    assert_eq!(plots.len(), PLOTS.len() + 3 * AXIS_PLOTS.len(), "{result}");
    for p in plots {
        assert!(
            p["width"].as_f64().unwrap() > 100.0 && p["height"].as_f64().unwrap() > 100.0,
            "{p}"
        );
    }
    assert!(
        std::fs::metadata(&png).unwrap().len() > 10_000,
        "a screenshot"
    );
}

/// `cone --passes 1` with all five axes tuned (`both`, 3 levels per gain, the surrogate search):
/// served as `oga-worker run` computes it, with the approximation measured in the report and a
/// panel per tuned axis on the page.
#[test]
fn a_five_axis_cone_job_gives_the_offline_schedule_and_a_panel_per_tuned_axis() {
    let dir = temp_dir("cone");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let _workers = [
        TestWorker::start(&server, "w1"),
        TestWorker::start(&server, "w2"),
    ];
    let mut spec = oga_api::spec::JobSpec::cone_example(1);
    spec.search.case = Case::Both;
    spec.search.preset = oga_engine::search::Preset::Paper;
    spec.search.levels = vec![-1, 0, 1];
    spec.search.evaluator = oga_engine::search::EvaluatorKind::Surrogate;
    spec.search.prepass_runs = Some(1);
    spec.search.approximation_steps = 2;
    let machine = oga_engine::profile::MachineProfile::mikron_ucp710();
    spec.reference_gains = Some(oga_api::spec::PartialAxes {
        x: Some(machine.axes.x.default_gains),
        y: Some(machine.axes.y.default_gains),
        z: Some(machine.axes.z.default_gains),
        a: Some(machine.axes.a.default_gains),
        c: Some(machine.axes.c.default_gains),
    });
    let job = server
        .client()
        .submit_json(&serde_json::to_string(&spec).unwrap(), None)
        .unwrap();
    let done = wait_final(&server.client(), &job.id, 3 * MINUTE);
    assert_eq!(done.status, JobStatus::Done, "{done:?}");
    assert!(
        same_bits(
            &served_schedule(&server, &job.id),
            &offline_schedule(&spec, &dir)
        ),
        "the served cone schedule differs from `oga-worker run`"
    );
    let report = server.client().report(&job.id).unwrap();
    let report: Report = serde_json::from_value(report).unwrap();
    assert_eq!(
        report.search.tuned_axes,
        [Axis::X, Axis::Y, Axis::Z, Axis::A, Axis::C]
    );
    assert_eq!(report.search.evaluator, EvaluatorKind::Surrogate);
    let check = report.search.approximation.as_ref().expect("measured");
    assert_eq!(check.exact, EvaluatorKind::Separable);
    assert_eq!(check.steps, 2);
    assert_eq!(report.oga.violations, 0);
    let html = text(&server, &format!("/jobs/{}", job.id));
    let evaluator = cell(&html, "search.evaluator");
    assert!(
        evaluator.starts_with(&format!(
            "surrogate: {} of 2 choices differ from separable",
            check.differing_choices
        )),
        "{evaluator}"
    );
    let overview = element(&html, "plot-gain-schedule", "</figure>");
    for axis in ["X", "Y", "Z", "A", "C"] {
        assert!(
            overview.contains(&format!("{axis}: KP, KF")),
            "no panel for {axis}"
        );
    }
}

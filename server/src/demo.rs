//! `oga-server demo`: a server with an embedded SQLite file and local workers on loopback,
//! submits `wave --passes N`, shows the progress and prints the REF vs OGA table.

use crate::http::Tokens;
use crate::store::{content_hash, NewJob, Policy, Store};
use crate::Config;
use oga_api::report::Report;
use oga_api::spec::JobSpec;
use oga_api::wire::JobStatus;
use oga_engine::search::Case;
use std::path::PathBuf;
use std::time::Duration;

/// Options of the demo.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    pub passes: usize,
    pub case: Case,
    pub workers: usize,
    /// Database file; a fresh one in the temporary directory by default.
    pub db: Option<PathBuf>,
    /// Keep serving the pages after the job until Ctrl-C.
    pub serve: bool,
}

/// Runs the demo; `Ok(true)` when the job finished.
pub async fn run(options: DemoOptions) -> Result<bool, String> {
    let db = options.db.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("oga-demo-{}.db", std::process::id()))
    });
    let worker = crate::local_workers::worker_binary();
    if !worker.exists() && which(&worker).is_none() {
        return Err(format!(
            "the local workers need the `oga-worker` binary next to oga-server ({} not found); \
             build both with `cargo build --release --bins`",
            worker.display()
        ));
    }
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .map_err(|e| e.to_string())?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let policy = Policy {
        lease_ms: 10_000,
        ..Policy::default()
    };
    // The demo submits and follows through the store, in process; the server's HTTP API and
    // the local workers do the rest. Opened first, so the migrations run once.
    let store = Store::open(&db, policy)
        .await
        .map_err(|e| format!("{}: {e}", db.display()))?;
    let config = Config {
        db: crate::store::Location::Sqlite(db.clone()),
        tokens: Tokens::default(),
        policy,
        local_workers: options.workers,
        worker_threads: 1,
    };
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(crate::serve(listener, config, async move {
        let _ = stop_rx.await;
    }));
    let base = format!("http://{addr}");
    let mut spec = JobSpec::wave_example(options.passes);
    spec.search.case = options.case;
    println!(
        "OGA demo: server on {base}, database {}, {} local workers; submitting `wave --passes {}`, case {}",
        db.display(),
        options.workers,
        options.passes,
        options.case.name()
    );
    let started = std::time::Instant::now();
    let outcome = follow(&store, &spec).await;
    // Report (and serve the pages) while the server runs; stop it once, whatever happened.
    let shown = async {
        let (job_id, status, report) = outcome?;
        if status != JobStatus::Done {
            return Err(format!("job {job_id} ended {}", status.as_str()));
        }
        print_table(&report);
        println!(
            "wall time    {:.1} s (plan, calibrate, search, verify)",
            started.elapsed().as_secs_f64()
        );
        println!("\njob page  {base}/jobs/{job_id}   (plots, summary, downloads)");
        println!("queue     {base}/");
        println!("schedule  {base}/v1/jobs/{job_id}/schedule   (CSV: ?format=csv; LinuxCNC: ?format=halstreamer, ?format=hal)");
        println!("report    {base}/v1/jobs/{job_id}/report");
        if options.serve {
            println!("Serving the pages until Ctrl-C.");
            crate::shutdown_signal().await;
        }
        Ok(())
    }
    .await;
    let _ = stop_tx.send(());
    let _ = server.await;
    shown?;
    println!(
        "The demo server has stopped; to browse again: oga-server serve --bind 127.0.0.1:8080 --db {}",
        db.display()
    );
    Ok(true)
}

/// Submits and polls until the job is final; returns its id, status and report.
async fn follow(store: &Store, spec: &JobSpec) -> Result<(String, JobStatus, Report), String> {
    let body = serde_json::to_string(spec).expect("specs serialise");
    let crate::http::ValidSpec {
        spec,
        canonical,
        calibration_descents,
    } = crate::http::validated_spec(body.as_bytes()).map_err(|e| e.to_string())?;
    let (job, _) = store
        .submit(NewJob {
            name: spec.name.as_deref(),
            submitter: Some("oga-demo"),
            priority: 0,
            search_case: spec.search.case,
            spec_json: &canonical,
            idempotency_key: None,
            body_hash: &content_hash(canonical.as_bytes()),
            calibration_descents,
        })
        .await
        .map_err(|e| e.to_string())?;
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg:<18} {bar:40} {pos}/{len} steps")
            .expect("valid template"),
    );
    loop {
        let row = store
            .job(&job.id)
            .await
            .map_err(|e| e.to_string())?
            .ok_or("the job vanished")?;
        let view = crate::http::view(store, &row)
            .await
            .map_err(|e| e.to_string())?;
        bar.set_length(view.progress.steps_total.max(1));
        bar.set_position(view.progress.steps_done);
        // The server's ETA of the phase (docs/design/eta.md), not the bar's own guess from steps:
        // the steps are the search's, and the prepare and verify phases make none.
        let eta = view
            .eta_s
            .map_or_else(|| "–".into(), |s| format!("{:.0} s", s.ceil()));
        bar.set_message(format!("{} eta {eta}", view.phase.as_str()));
        if view.status.is_final() {
            bar.finish_and_clear();
            if view.status != JobStatus::Done {
                return Err(format!(
                    "job {} {}: {}",
                    view.id,
                    view.status.as_str(),
                    view.error.unwrap_or_default()
                ));
            }
            let hashes = store
                .result_hashes(&view.id)
                .await
                .map_err(|e| e.to_string())?
                .ok_or("a done job without its result")?;
            let (_, bytes) = store
                .artifact(&hashes.report)
                .await
                .map_err(|e| e.to_string())?
                .ok_or("the report artefact is missing")?;
            let report: Report = serde_json::from_slice(&bytes).map_err(|e| e.to_string())?;
            return Ok((view.id, view.status, report));
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

fn print_table(r: &Report) {
    println!("\n             |ε_C| mean      rms      max      p95   (µm)");
    for (name, m) in [("REF", r.reference), ("OGA", r.oga.contour())] {
        println!(
            "{name:<12} {:9.3} {:9.3} {:9.3} {:9.3}",
            m.mean_abs_um, m.rms_um, m.max_abs_um, m.p95_abs_um
        );
    }
    println!(
        "improvement  {:.3} %   constraint violations {} (checked on the true run)   {} segments ({} independent)",
        r.oga.improvement_pct,
        r.oga.violations,
        r.segments.count,
        r.segments.independent_boundaries
    );
    if let Some(d) = &r.dense {
        match &d.chords {
            Some(c) => println!(
                "measured     against the planned path; against the 6 ms chords (the paper's \
                 measure) {:.3} %",
                c.improvement_pct
            ),
            None => println!(
                "measured     against the 6 ms chords; against the planned path {:.3} %",
                d.improvement_pct
            ),
        }
    }
    if let Some(h) = &r.held_out {
        let ceiling = h.worst_ceiling().map_or_else(String::new, |(floor, ceiling)| {
                format!("; its floor {floor:.3} µm, which no gain removes: perfect tracking would show {ceiling:.2} %")
            });
        println!(
            "held out     worst {:.2} % ({}{ceiling}), median {:.2} % on {} models no search \
             scores on: what to expect on the machine",
            h.worst_pct,
            h.worst_variant,
            h.median_pct,
            h.cases.len()
        );
        if let Some(p) = &h.worst_share_of_possible {
            println!(
                "             {:.0} % of the nominal kept on the worst model, {:.0} % of what each \
                 allows ({})",
                100.0 * h.worst_share,
                100.0 * p.share,
                p.variant
            );
        }
    }
}

/// `name` on the `PATH`, if it is a bare name found there.
fn which(name: &std::path::Path) -> Option<PathBuf> {
    if name.components().count() != 1 {
        return None;
    }
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| std::path::Path::new(d).join(name))
        .find(|p| p.exists())
}

//! Server-rendered pages for people: the shared queue (`/`) and one job with the paper's plots
//! (`/jobs/{id}`). Plain HTML with inline SVG from `oga-plots`; no JavaScript. Pages that show
//! something still moving refresh themselves every few seconds (`<meta http-equiv=refresh>`).
//!
//! With tokens configured, a browser cannot send a bearer header, so pages (and the downloads
//! they link) also accept the client token as `?token=…`, and the links carry it.

use super::{job_row_or_404, parse_cursor, view, ApiError, AppState, BrowserAuth, Path, Query};
use axum::extract::State;
use axum::response::Html;
use oga_api::figures::{Figures, Plot};
use oga_api::report::Report;
use oga_api::wire::{JobStatus, JobView, Phase};
use serde::Deserialize;
use std::fmt::Write;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PageQuery {
    /// Read by [`BrowserAuth`].
    #[allow(dead_code)]
    token: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct QueueQuery {
    /// Read by [`BrowserAuth`].
    #[allow(dead_code)]
    token: Option<String>,
    /// Where the page of jobs starts: the `older jobs` link of the page before.
    cursor: Option<String>,
}

/// Jobs per page of the queue page (and most running jobs listed above it).
const QUEUE_PAGE_JOBS: i64 = 100;

/// Writes a table of `rows` with the HTML id `id`; returns whether one of them still moves.
async fn job_table(
    state: &AppState,
    rows: &[crate::store::JobRow],
    id: &str,
    carry: &str,
    body: &mut String,
) -> Result<bool, ApiError> {
    let _ = write!(
        body,
        "<table id=\"{id}\"><tr><th class=\"l\">job</th><th class=\"l\">submitter</th><th>case</th>\
         <th>status</th><th class=\"l\">progress</th><th>REF mean |ε_C| µm</th><th>OGA mean |ε_C| µm</th></tr>",
    );
    let mut moving = false;
    for row in rows {
        let v = view(&state.store, row).await?;
        moving |= !v.status.is_final();
        let name = v.name.as_deref().unwrap_or(&v.id);
        let _ = write!(
            body,
            "<tr data-job=\"{id}\"><td class=\"l\"><a href=\"/jobs/{id}{carry}\">{}</a></td><td class=\"l\">{}</td>\
             <td>{}</td><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td></tr>",
            escape(name),
            escape(v.submitter.as_deref().unwrap_or("")),
            escape(v.case.name()),
            escape(v.status.as_str()),
            progress_cell(&v),
            um(v.ref_mean_abs_um),
            um(v.oga_mean_abs_um),
            id = escape(&v.id),
        );
    }
    body.push_str("</table>");
    Ok(moving)
}

/// A worker not heard from for this long is shown as gone, ms.
const GONE_AFTER_MS: i64 = 120_000;
/// A worker not heard from for this long is no longer listed, ms.
const HIDDEN_AFTER_MS: i64 = 3_600_000;

/// The query string to carry in links: `?token=…`, percent-encoded, or nothing.
fn carry(auth: &BrowserAuth) -> String {
    auth.token.as_deref().map_or_else(String::new, |t| {
        format!("?token={}", escape(&percent_encode(t)))
    })
}

/// Percent-encodes everything but the URI's unreserved characters (RFC 3986 §2.3).
pub fn percent_encode(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for b in text.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
            out.push(b as char);
        } else {
            let _ = write!(out, "%{b:02X}");
        }
    }
    out
}

/// Escapes text for HTML content and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

const STYLE: &str = "body{font:14px/1.4 system-ui,sans-serif;margin:24px;color:#222;max-width:1100px}\
table{border-collapse:collapse;margin:8px 0 20px}th,td{border:1px solid #ccc;padding:4px 8px;text-align:right}\
th{background:#f3f3f3}td.l,th.l{text-align:left}progress{width:140px}\
figure{margin:18px 0;border:1px solid #ddd;padding:8px}figcaption{font-weight:600;margin-bottom:4px}\
.err{color:#a00}a{color:#1f77b4}";

fn page(title: &str, refresh: bool, body: &str) -> Html<String> {
    let meta = if refresh {
        "<meta http-equiv=\"refresh\" content=\"3\">"
    } else {
        ""
    };
    Html(format!(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><link rel=\"icon\" href=\"data:,\">{meta}\
         <title>{}</title><style>{STYLE}</style></head><body>{body}</body></html>",
        escape(title)
    ))
}

fn um(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{v:.3}"))
}

fn progress_cell(v: &JobView) -> String {
    let p = &v.progress;
    let eta = v
        .eta_s
        .map_or_else(String::new, |e| format!(", ETA {:.0} s", e.ceil()));
    let tasks = &v.phase_tasks;
    let phase = match v.phase {
        Phase::Finished => String::new(),
        phase => format!("{phase}: {} of {} tasks done · ", tasks.done, tasks.total),
    };
    format!(
        "{phase}<progress value=\"{}\" max=\"{}\"></progress> {} / {} steps{eta}",
        p.steps_done,
        p.steps_total.max(1),
        p.steps_done,
        p.steps_total
    )
}

/// `/`: the shared queue — jobs, workers, recent failures.
pub(crate) async fn queue(
    State(state): State<AppState>,
    auth: BrowserAuth,
    Query(query): Query<QueueQuery>,
) -> Result<Html<String>, ApiError> {
    let carry = carry(&auth);
    let after = query.cursor.as_deref().map(parse_cursor).transpose()?;
    let mut body = String::from("<h1>OGA queue</h1>");
    let mut moving = false;
    // The running jobs first, on every page: the page of all jobs may not reach them.
    let running = state
        .store
        .jobs(Some(JobStatus::Running), None, QUEUE_PAGE_JOBS)
        .await?;
    if !running.is_empty() {
        body.push_str("<h2>Running</h2>");
        moving = true;
        job_table(&state, &running, "running", &carry, &mut body).await?;
    }
    body.push_str("<h2>Jobs</h2>");
    let rows = state.store.jobs(None, after, QUEUE_PAGE_JOBS).await?;
    moving |= job_table(&state, &rows, "jobs", &carry, &mut body).await?;
    if rows.len() as i64 == QUEUE_PAGE_JOBS {
        let last = rows.last().expect("a full page");
        let token = auth.token.as_deref().map_or_else(String::new, |t| {
            format!("&amp;token={}", escape(&percent_encode(t)))
        });
        let _ = write!(
            body,
            "<p><a id=\"older\" href=\"/?cursor={}_{}{token}\">older jobs</a></p>",
            last.created_ms,
            escape(&percent_encode(&last.id))
        );
    }
    body.push_str("<h2>Workers</h2><table id=\"workers\"><tr><th class=\"l\">name</th>\
                   <th class=\"l\">host</th><th>last heartbeat</th><th class=\"l\">current task</th></tr>");
    let now = state.store.now_ms();
    for w in state.store.workers(now - HIDDEN_AFTER_MS).await? {
        let task = match w.current_task {
            _ if now - w.last_seen_ms > GONE_AFTER_MS => "gone (no heartbeat)".into(),
            Some(t) => match state.store.task_of(t).await? {
                Some((job, kind)) => format!(
                    "{kind} of <a href=\"/jobs/{job}{carry}\">{}</a>",
                    escape(&job[..job.len().min(8)]),
                    kind = escape(kind.as_str()),
                    job = escape(&job)
                ),
                None => format!("task {t}"),
            },
            None => "idle".into(),
        };
        let _ = write!(
            body,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:.1} s ago</td><td class=\"l\">{task}</td></tr>",
            escape(&w.name),
            escape(&w.host),
            (now - w.last_seen_ms).max(0) as f64 / 1000.0
        );
    }
    body.push_str(
        "</table><h2>Recent failures</h2><table id=\"failures\"><tr><th class=\"l\">job</th>\
                   <th class=\"l\">task</th><th class=\"l\">error</th></tr>",
    );
    for f in state.store.recent_failures(10).await? {
        let (job, kind, error) = (f.job_id, f.kind.as_str(), f.error);
        let _ = write!(
            body,
            "<tr><td class=\"l\"><a href=\"/jobs/{job}{carry}\">{short}</a></td><td class=\"l\">{}</td>\
             <td class=\"l err\">{}</td></tr>",
            escape(kind),
            escape(&error),
            short = escape(&job[..job.len().min(8)]),
            job = escape(&job),
        );
    }
    body.push_str("</table><p><a href=\"/v1/openapi.json\">API (OpenAPI)</a> · <a href=\"/metrics\">metrics</a></p>");
    Ok(page("OGA queue", moving, &body))
}

/// The contour metrics of `ref` and `oga` in the summary table's column order; each cell's id is
/// `<ref|oga>.<metric>`, the report's own field names.
pub const CONTOUR_METRICS: [&str; 5] = [
    "mean_abs_um",
    "rms_um",
    "max_abs_um",
    "p95_abs_um",
    "tracking_mean_um",
];

/// The contour metrics in [`CONTOUR_METRICS`] order.
fn contour_cells(m: &oga_api::report::ContourMetrics) -> [f64; 5] {
    [
        m.mean_abs_um,
        m.rms_um,
        m.max_abs_um,
        m.p95_abs_um,
        m.tracking_mean_um,
    ]
}

/// The summary table REF vs OGA; each cell's id names its place in the report.
fn summary_table(report: &Report, wall_s: Option<f64>) -> String {
    let mut t = String::from(
        "<table id=\"summary\"><tr><th class=\"l\">µm</th><th>mean |ε_C|</th><th>RMS ε_C</th>\
         <th>max |ε_C|</th><th>p95 |ε_C|</th><th>mean tracking error e_t</th></tr>",
    );
    let against_path = |m: &oga_engine::contour::ErrorSummary| {
        [
            Some(m.mean_abs_um),
            Some(m.rms_um),
            Some(m.max_abs_um),
            Some(m.p95_abs_um),
            None,
        ]
    };
    let polyline = |m: &oga_api::report::ContourMetrics| contour_cells(m).map(Some);
    let mut rows = vec![
        ("REF", "ref", polyline(&report.reference)),
        ("OGA", "oga", polyline(&report.oga.contour())),
    ];
    if let Some(d) = &report.dense {
        rows.push((
            "REF against the path",
            "dense.ref",
            against_path(&d.reference),
        ));
        rows.push(("OGA against the path", "dense.oga", against_path(&d.oga)));
    }
    for (label, key, cells) in rows {
        let _ = write!(t, "<tr><th class=\"l\">{label}</th>");
        for (name, v) in CONTOUR_METRICS.iter().zip(cells) {
            let _ = write!(t, "<td id=\"{key}.{name}\">{}</td>", um(v));
        }
        t.push_str("</tr>");
    }
    t.push_str("</table><table id=\"outcome\">");
    let ex = |e: &oga_engine::search::Exceedances| {
        format!(
            "velocity {}, acceleration {}, jerk {}, current {}, current change {}",
            e.velocity, e.acceleration, e.jerk, e.current, e.current_change
        )
    };
    let seg = &report.segments;
    let mut rows = Vec::new();
    if let Some(d) = &report.dense {
        rows.push((
            format!(
                "improvement against the planned path ({} points per 6 ms sample)",
                d.points_per_sample
            ),
            "dense.improvement_pct",
            format!("{:.2} %", d.improvement_pct),
        ));
        if let Some(c) = &d.chords {
            rows.push((
                "improvement against the 6 ms reference polyline (the paper's measure)".to_string(),
                "dense.chords.improvement_pct",
                format!("{:.2} %", c.improvement_pct),
            ));
        }
    }
    let fixed = [
        (
            match report.search.objective {
                oga_engine::search::Objective::Chords => {
                    "improvement against the 6 ms reference polyline (what the search minimises)"
                }
                oga_engine::search::Objective::Path => {
                    "improvement, the headline (against the planned path, what the search minimises)"
                }
            },
            "oga.improvement_pct",
            format!("{:.2} %", report.oga.improvement_pct),
        ),
        (
            "constraint violations (docs/model.md §7 rule, checked on the true stitched run; 0 by construction)",
            "oga.violations",
            report.oga.violations.to_string(),
        ),
        (
            "samples over a limit, REF",
            "ref_limit_exceedances",
            ex(&report.ref_limit_exceedances),
        ),
        (
            "samples over a limit, OGA (allowed where holding is no better)",
            "oga.limit_exceedances",
            ex(&report.oga.limit_exceedances),
        ),
        (
            "restart point",
            "restart.kind",
            format!(
                "{} (held there alone: {:.3} µm, {:.1} %)",
                report.restart.kind.name(),
                report.restart.held_mean_abs_um,
                report.restart.held_improvement_pct
            ),
        ),
        (
            "search preset (searches per segment; with several, how often each was kept)",
            "search.preset",
            preset_summary(report),
        ),
        (
            "segment searches (pieces of the part)",
            "segments.count",
            format!("{} ({} pieces)", seg.count, seg.per_segment.len()),
        ),
        (
            "independent boundaries / anchored seams / inner seams",
            "segments.boundaries",
            format!(
                "{} / {} / {}",
                seg.independent_boundaries, seg.anchored_seams, seg.inner_seams
            ),
        ),
        (
            "whole pieces that keep K* held (the search lost on them; measured)",
            "segments.fallbacks",
            format!("{} of {}", seg.fallbacks, seg.safeguarded),
        ),
        (
            "samples searched again at the boundaries",
            "segments.seam_steps",
            seg.seam_steps.to_string(),
        ),
        ("search steps", "search.steps", report.search.steps.to_string()),
        (
            "combinations per step",
            "search.combinations_per_step",
            report.search.combinations_per_step.to_string(),
        ),
        (
            "evaluator (an approximate one measured against the exact search)",
            "search.evaluator",
            evaluator_summary(&report.search),
        ),
        (
            "wall time (first claim to done)",
            "wall_s",
            wall_s.map_or("–".into(), |s| format!("{s:.1} s")),
        ),
    ];
    rows.extend(fixed.map(|(label, id, value)| (label.to_string(), id, value)));
    if let Some(plan) = &report.trajectory.plan {
        rows.splice(0..0, plan_rows(plan));
    }
    if let Some(d) = &report.dense {
        // Beside the improvements it qualifies: after the headline row, whatever came before.
        let at = rows
            .iter()
            .position(|r| r.1 == "oga.improvement_pct")
            .map_or(rows.len(), |i| i + 1);
        rows.insert(
            at,
            (
                "chord sag of the 6 ms reference polyline (how far it lies inside the path)"
                    .to_string(),
                "dense.chord_sag",
                format!(
                    "max {:.3} µm, mean {:.3} µm",
                    d.chord_sag.max_abs_um, d.chord_sag.mean_abs_um
                ),
            ),
        );
    }
    for (label, id, value) in rows {
        let _ = write!(
            t,
            "<tr><th class=\"l\">{}</th><td id=\"{id}\">{}</td></tr>",
            escape(&label),
            escape(&value)
        );
    }
    t.push_str("</table>");
    t
}

/// What the planner made of the tool path: the path's distance from the programmed points
/// beside the contour errors above, the rests and their causes, programmed against planned time.
fn plan_rows(plan: &oga_engine::plan::PlanSummary) -> Vec<(String, &'static str, String)> {
    let d = &plan.deviation;
    let deviation = match &plan.tolerance {
        Some(t) => format!(
            "max {:.2} µm, mean {:.2} µm, tool axis max {:.4}° over {} points (measured; \
             tolerance {:.1} µm, {:.2}°)",
            d.max_um,
            d.mean_um,
            d.max_orientation_deg,
            d.points,
            1e3 * t.position_mm,
            t.orientation_deg
        ),
        None => "0: through every programmed point (by construction)".to_string(),
    };
    let causes: Vec<String> = plan
        .stops
        .iter()
        .map(|(c, n)| format!("{} {n}", c.name()))
        .collect();
    let stops = format!(
        "{} ({}); near stops inside a run {}; plunge samples not counted as cutting {}",
        plan.stops.values().sum::<usize>(),
        causes.join(", "),
        plan.near_stops,
        plan.plunge_samples
    );
    let m = &plan.slow_moves;
    let limits: Vec<String> = m.by_limit.iter().map(|(k, n)| format!("{k} {n}")).collect();
    let time = format!(
        "cutting {:.2} s planned for {:.2} s programmed (all motion {:.2} s for {:.2} s); {} of \
         {} moves more than 10 % slower{}",
        plan.planned_cutting_s,
        plan.programmed_cutting_s,
        plan.planned_s,
        plan.programmed_s,
        m.count,
        m.moves,
        if limits.is_empty() {
            String::new()
        } else {
            format!(" ({})", limits.join(", "))
        }
    );
    vec![
        (
            "planned path from the programmed points".to_string(),
            "trajectory.plan.deviation",
            deviation,
        ),
        (
            "rests of the planned motion".to_string(),
            "trajectory.plan.stops",
            stops,
        ),
        (
            "planned against programmed time".to_string(),
            "trajectory.plan.time",
            time,
        ),
    ]
}

/// The held-out models first: what the user should expect on the machine. Each cell's id names
/// its place in the report (`held_out.cases[i].…`).
fn held_out_table(h: &oga_engine::heldout::HeldOut) -> String {
    let mut t = format!(
        "<h2>What to expect on the machine</h2><p id=\"held-out\">The schedule and K* on {} \
         held-out models of another structure, which no search scores on: worst {:.2} % ({}), \
         median {:.2} %, {:.0} % of the nominal {:.2} % kept.",
        h.cases.len(),
        h.worst_pct,
        escape(&h.worst_variant),
        h.median_pct,
        100.0 * h.worst_share,
        h.nominal_pct,
    );
    if let Some((floor, ceiling)) = h.worst_ceiling() {
        let _ = write!(
            t,
            " Its floor, {} µm with every motor exactly on its setpoint, is what lies between \
             motor and tool, which no gain removes: perfect tracking would show {ceiling:.2} % \
             there, and the schedule shows {:.0} % of that.",
            um(Some(floor)),
            100.0 * h.worst_pct / ceiling,
        );
    }
    if let Some(p) = &h.worst_share_of_possible {
        let _ = write!(
            t,
            " Of what each model allows (the nominal improvement, or the model's ceiling where \
             lower), the schedule keeps <span id=\"held_out.worst_share_of_possible.share\">{:.0} %\
             </span> on the worst, {}.",
            100.0 * p.share,
            escape(&p.variant),
        );
    }
    t.push_str(
        " The floor column is measured, never assumed: the contour error of the axes when every \
         motor follows its setpoint exactly (on a model without lost motion, the setpoints' own).</p>",
    );
    t.push_str(&cases_table(
        "held_out",
        true,
        h.cases.iter().map(|c| {
            (
                c.variant.as_str(),
                c.ref_mean_abs_um,
                c.oga_mean_abs_um,
                c.improvement_pct,
                c.floor_um,
            )
        }),
    ));
    t
}

/// The schedule and `K*` replayed on perturbed models, one row per model; each cell's id names
/// its place in the report (`robustness.cases[i].…`).
fn robustness_table(r: &oga_engine::robustness::Robustness) -> String {
    let mut t = format!(
        "<h2>Robustness to model error</h2><p id=\"robustness\">The same schedule and K* on {} \
         perturbed models: worst {:.2} % ({}), median {:.2} %, {:.0} % of the nominal {:.2} % kept; \
         most harmful: {}. These perturbations change REF as much as OGA.</p>",
        r.cases.len(),
        r.worst_pct,
        escape(&r.worst_case),
        r.median_pct,
        100.0 * r.worst_share,
        r.nominal_pct,
        escape(&r.most_harmful)
    );
    t.push_str(&cases_table(
        "robustness",
        false,
        r.cases.iter().map(|c| {
            (
                c.label.as_str(),
                c.ref_mean_abs_um,
                c.oga_mean_abs_um,
                c.improvement_pct,
                None,
            )
        }),
    ));
    t
}

/// One row per model — its name, REF and OGA mean |ε_C| (µm), the improvement (%) and, with
/// `with_floor`, the floor (µm; `None` in a report stored before floors) — in a table
/// `{section}-cases` whose cells are `{section}.cases[i].…`.
fn cases_table<'a>(
    section: &str,
    with_floor: bool,
    rows: impl Iterator<Item = (&'a str, f64, f64, f64, Option<f64>)>,
) -> String {
    let mut t = format!(
        "<table id=\"{}-cases\"><tr><th class=\"l\">model</th><th>REF mean |ε_C| µm</th>\
         <th>OGA mean |ε_C| µm</th><th>improvement</th>{}</tr>",
        section.replace('_', "-"),
        if with_floor { "<th>floor µm</th>" } else { "" }
    );
    for (i, (name, reference, oga, improvement, floor)) in rows.enumerate() {
        let _ = write!(
            t,
            "<tr><th class=\"l\">{}</th><td id=\"{section}.cases[{i}].ref_mean_abs_um\">{}</td>\
             <td id=\"{section}.cases[{i}].oga_mean_abs_um\">{}</td>\
             <td id=\"{section}.cases[{i}].improvement_pct\">{:.2} %</td>",
            escape(name),
            um(Some(reference)),
            um(Some(oga)),
            improvement
        );
        if with_floor {
            let _ = write!(
                t,
                "<td id=\"{section}.cases[{i}].floor_um\">{}</td>",
                um(floor)
            );
        }
        t.push_str("</tr>");
    }
    t.push_str("</table>");
    t
}

/// `/jobs/{id}`: one job — summary, plots, downloads.
pub(crate) async fn job(
    State(state): State<AppState>,
    auth: BrowserAuth,
    Path(id): Path<String>,
    Query(_query): Query<PageQuery>,
) -> Result<Html<String>, ApiError> {
    let carry = carry(&auth);
    let row = job_row_or_404(&state, &id).await?;
    let v = view(&state.store, &row).await?;
    let title = v.name.clone().unwrap_or_else(|| v.id.clone());
    let mut body = format!(
        "<p><a href=\"/{carry}\">← queue</a></p><h1>{}</h1><p>job <code>{}</code> · case {} · {} · {}</p>",
        escape(&title),
        escape(&v.id),
        escape(v.case.name()),
        escape(v.status.as_str()),
        progress_cell(&v)
    );
    if let Some(e) = &v.error {
        let _ = write!(body, "<p class=\"err\">{}</p>", escape(e));
    }
    let Some(result) = state.store.result_hashes(&id).await? else {
        body.push_str("<p>The summary and the plots appear here when the job is done.</p>");
        return Ok(page(&title, !v.status.is_final(), &body));
    };
    let load = |hash: String| {
        let store = state.store.clone();
        async move {
            store
                .artifact(&hash)
                .await?
                .map(|(_, b)| b)
                .ok_or_else(|| ApiError::Internal(format!("artefact {hash} missing")))
        }
    };
    let report: Report = serde_json::from_slice(&load(result.report).await?)
        .map_err(|e| ApiError::Internal(e.to_string()))?;
    if let Some(h) = &report.held_out {
        body.push_str(&held_out_table(h));
    }
    body.push_str("<h2>REF vs OGA</h2>");
    let wall_s = row
        .started_ms
        .zip(row.finished_ms)
        .map(|(a, b)| (b - a) as f64 / 1000.0);
    body.push_str(&summary_table(&report, wall_s));
    if let Some(r) = &report.robustness {
        body.push_str(&robustness_table(r));
    }
    let base = format!("/v1/jobs/{}", escape(&id));
    // The query string before a further parameter: `?` or `?token=…&`.
    let sep = |c: &str| {
        if c.is_empty() {
            "?".to_string()
        } else {
            format!("{c}&amp;")
        }
    };
    let _ = write!(
        body,
        "<p>Download: schedule <a href=\"{base}/schedule{carry}\">JSON</a> · \
         <a href=\"{base}/schedule{c}format=csv\">CSV</a> · LinuxCNC \
         <a href=\"{base}/schedule{c}format=halstreamer\">halstreamer data</a> + \
         <a href=\"{base}/schedule{c}format=hal\">HAL snippet</a> (1 ms servo period, joints X0 Y1 Z2 A3 C4; \
         set <code>servo_period_s</code> and <code>joints=y=1,z=2,a=3</code> in the link to change) · \
         <a href=\"{base}/report{carry}\">report</a></p>",
        c = sep(&carry),
    );
    match result.figures {
        None => body.push_str("<p>This job finished before plots existed.</p>"),
        Some(hash) => {
            let bytes = load(hash).await?;
            // The plots the server drew when it checked the verification; a job verified before
            // protocol 6 stored the series instead, drawn here.
            let plots = tokio::task::spawn_blocking(move || {
                if let Ok(plots) = serde_json::from_slice::<Vec<Plot>>(&bytes) {
                    return Ok(plots);
                }
                let figures: Figures = serde_json::from_slice(&bytes).map_err(|e| e.to_string())?;
                oga_plots::all(&figures)
            })
            .await
            .map_err(|e| ApiError::Internal(e.to_string()))?
            .map_err(ApiError::Internal)?;
            body.push_str("<h2>Plots</h2>");
            for p in plots {
                let _ = write!(
                    body,
                    "<figure id=\"plot-{}\" aria-label=\"{}\">{}</figure>",
                    escape(&p.name),
                    escape(&p.title),
                    p.svg
                );
            }
        }
    }
    Ok(page(&title, false, &body))
}

/// The evaluator that ran and, when it is approximate, its measured gap to the exact search.
fn evaluator_summary(search: &oga_api::report::SearchMetrics) -> String {
    let name = search.evaluator.name();
    match &search.approximation {
        None => format!("{name} (exact)"),
        Some(c) => format!(
            "{name}: {} of {} choices differ from {} from step {}, {:.2} % of its cost reduction \
             missed; {:.0} vs {:.0} combinations scored per step",
            c.differing_choices,
            c.steps,
            c.exact.name(),
            c.from_step,
            c.missed_reduction_pct,
            c.scored_per_step[0],
            c.scored_per_step[1]
        ),
    }
}

/// The preset, its searches per segment and, with a portfolio, how often each search was kept.
fn preset_summary(report: &Report) -> String {
    let search = &report.search;
    let mut text = format!(
        "{}, {} per segment",
        search.preset.name(),
        search.searches_per_segment
    );
    let kept: Vec<String> = report
        .kept_per_search()
        .into_iter()
        .map(|(c, n)| format!("{} {n}", c.name()))
        .collect();
    if !kept.is_empty() {
        let _ = write!(text, ": kept {}", kept.join(", "));
    }
    text
}

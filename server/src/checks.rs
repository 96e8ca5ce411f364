//! What a worker's result must say, checked against what the server knows: pure functions of
//! domain values (no SQL, no HTTP), so a second store backend shares them and tests need no
//! database. A worker holds a token, not the truth: the trust boundary (ARCHITECTURE.md,
//! "Trust boundary") is that the server stores a schedule only when these hold.
//!
//! - [`check_schedule`]: the schedule the server exports has the job's axes once each in axis
//!   order, one row per planned sample at `k·Ts`, an arc length that starts at 0 and never
//!   decreases, every gain finite and inside the profile's ranges (which the stability check
//!   keeps inside the stability bounds), and the server's own units.
//! - [`check_plan`]: a prepared trajectory is the server's own plan of the spec, bit for bit (the
//!   plan is a pure function of the spec).
//! - [`check_figures`]: the report's headline figures are those of the schedule simulated once
//!   more, by the server: REF and OGA mean |ε_C| and the improvement, the first held-out model
//!   (the independent simulator), the held-out summary from its cases, and the gain activity.
//!   Its two nominal runs give the series the server draws the job page's plots from, so a
//!   page never shows what a worker drew.
//! - [`check_lattice`]: the gain offsets a segment or a pre-pass delivers are lattice points of
//!   the job's tuned axes whose gains lie in the profile's ranges.
//!
//! - [`check_prepared`], [`check_prepass`], [`check_segment`]: a result is one of its task
//!   (its segment, its search, the plan of the job's segments), with finite errors.
//!
//! [`check_delivery`] runs the checks a task's result needs, before the store's transaction (they
//! simulate and plan, which must not hold the write lock); the store then checks what it alone
//! knows (segment plans, task counts, the other tasks' results).

use oga_api::figures::Figures;
use oga_api::report::Report;
use oga_api::spec::JobSpec;
use oga_api::wire::{PreparedArtifact, ScheduleDoc, TaskKind, VerifyArtifact, KP_UNIT};
use oga_engine::activity::{schedule_activity, GainActivity};
use oga_engine::axis::Gains;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::calibrate::{best_descent, check_descent, Descent};
use oga_engine::contour::improvement_pct;
use oga_engine::error::FieldError;
use oga_engine::heldout::{self, HeldOut, HeldOutCase, HeldOutPart};
use oga_engine::profile::MachineProfile;
use oga_engine::search::{chosen_start, rests_inside_cutting, PrepassOutcome};
use oga_engine::search::{is_safeguarded, plan_segments, Safeguard, SegmentResult, SegmentSpec};
use oga_engine::search::{Offsets, Problem};
use oga_engine::trajectory::Trajectory;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;

/// Relative difference under which a re-simulated figure equals the reported one (the engine is
/// deterministic, so they are bit-identical when the worker ran this server's code).
pub const FIGURE_TOLERANCE: f64 = 1e-9;

/// Checks what an export writes: the axes once each in axis order, the server's units, the
/// profile's IPO period, and every gain finite and inside the profile's ranges (Eq. 20; the
/// profile's own check keeps the ranges inside the stability bounds). Errors name the field
/// under `schedule`.
pub fn check_gains(schedule: &ScheduleDoc, profile: &MachineProfile) -> Result<(), FieldError> {
    let at = |f: &str| format!("schedule.{f}");
    if schedule.axes != Axis::ALL {
        return Err(FieldError::new(
            at("axes"),
            "must list x, y, z, a, c once each, in that order",
        ));
    }
    if schedule.kp_unit != KP_UNIT {
        return Err(FieldError::new(
            at("kp_unit"),
            format!("must be the server's unit `{KP_UNIT}`"),
        ));
    }
    let ts = profile.ipo_period_s;
    if schedule.ipo_period_s != ts {
        return Err(FieldError::new(
            at("ipo_period_s"),
            format!("must be the profile's IPO period {ts} s"),
        ));
    }
    for (k, row) in schedule.rows.iter().enumerate() {
        if row.gains.len() != Axis::ALL.len() {
            return Err(FieldError::new(
                at(&format!("rows[{k}].gains")),
                "needs one [KP, KF] per axis",
            ));
        }
        for (axis, &[kp, kf]) in Axis::ALL.iter().zip(&row.gains) {
            let p = &profile.axes[*axis];
            Gains { kp, kf }
                .validate_in(p.kp_range, p.kf_range)
                .map_err(|e| {
                    FieldError::new(
                        at(&format!("rows[{k}].gains.{}.{}", axis.name(), e.field)),
                        e.message,
                    )
                })?;
        }
    }
    Ok(())
}

/// Checks a schedule against the job's profile and planned trajectory: [`check_gains`], and one
/// row per planned sample at `k·Ts` with an arc length that starts at 0 and never decreases.
pub fn check_schedule(
    schedule: &ScheduleDoc,
    profile: &MachineProfile,
    trajectory: &Trajectory,
) -> Result<(), FieldError> {
    check_gains(schedule, profile)?;
    if schedule.rows.len() != trajectory.len() {
        return Err(FieldError::new(
            "schedule.rows",
            format!(
                "has {} rows for the {} planned samples",
                schedule.rows.len(),
                trajectory.len()
            ),
        ));
    }
    let ts = profile.ipo_period_s;
    let mut last_s = 0.0;
    for (k, row) in schedule.rows.iter().enumerate() {
        let field = |f: &str| format!("schedule.rows[{k}].{f}");
        if row.t_s != k as f64 * ts {
            return Err(FieldError::new(field("t_s"), format!("must be {k}·Ts")));
        }
        let s_ok = row.s_mm.is_finite() && row.s_mm >= last_s && (k > 0 || row.s_mm == 0.0);
        if !s_ok {
            return Err(FieldError::new(
                field("s_mm"),
                "must start at 0 and never decrease",
            ));
        }
        last_s = row.s_mm;
    }
    Ok(())
}

/// The gains of every sample of a checked schedule.
pub fn schedule_gains(schedule: &ScheduleDoc) -> Vec<PerAxis<Gains>> {
    schedule
        .rows
        .iter()
        .map(|r| {
            PerAxis::from_fn(|a| {
                let [kp, kf] = r.gains[a.index()];
                Gains { kp, kf }
            })
        })
        .collect()
}

/// Checks that `delivered` is the server's own plan of `spec`, bit for bit; the error names the
/// first sample that differs.
pub fn check_plan(spec: &JobSpec, delivered: &Trajectory) -> Result<(), FieldError> {
    let profile = spec.validate()?;
    let planned = spec.prepare_trajectory(&profile)?;
    if planned.len() != delivered.len() {
        return Err(FieldError::new(
            "result.trajectory.setpoints",
            format!(
                "has {} samples; the job's tool path plans to {}",
                delivered.len(),
                planned.len()
            ),
        ));
    }
    let first = (0..planned.len()).find(|&k| {
        planned.setpoints[k] != delivered.setpoints[k]
            || planned.cutting[k] != delivered.cutting[k]
            || planned.programmed_feed_mm_s[k] != delivered.programmed_feed_mm_s[k]
    });
    match first {
        Some(k) => Err(FieldError::new(
            format!("result.trajectory.setpoints[{k}]"),
            "differs from the server's plan of the job's tool path",
        )),
        None => Ok(()),
    }
}

/// Simulates the schedule and `K*` once more, on the nominal model and on the first held-out
/// model, and checks the report's REF, OGA, improvement and held-out figures against them: the
/// report's own, or with a robustness task (`beside_robustness`: the verify sent its share of
/// the perturbed models) the verify's `part` of them, which the server joins with that task's
/// replays later. Returns the series of those two nominal runs that the job page plots: the
/// server draws them itself.
pub fn check_figures(
    spec: &JobSpec,
    prepared: &PreparedArtifact,
    schedule: &ScheduleDoc,
    report: &Report,
    part: Option<&HeldOutPart>,
    beside_robustness: bool,
) -> Result<Figures, FieldError> {
    let profile = spec.validate()?;
    let tool = spec.tool(&profile)?;
    let problem = Problem::new(
        &profile,
        &spec.search,
        &prepared.tuned,
        prepared.reference_gains,
    );
    let machine = spec.machine(profile, tool, prepared.trajectory.clone())?;
    let cutting = &machine.trajectory.cutting;
    let reference_run = machine.simulate_constant(prepared.reference_gains);
    let reference = reference_run.contour_summary(cutting).mean_abs_um;
    let gains = schedule_gains(schedule);
    let oga_run = machine.simulate(|k| gains[k.min(gains.len() - 1)]);
    let oga = oga_run.contour_summary(cutting).mean_abs_um;
    let improvement = improvement_pct(reference, oga);
    let mut figures = vec![
        (
            "report.reference.mean_abs_um".to_string(),
            report.reference.mean_abs_um,
            reference,
        ),
        ("report.oga.mean_abs_um".into(), report.oga.mean_abs_um, oga),
        (
            "report.oga.improvement_pct".into(),
            report.oga.improvement_pct,
            improvement,
        ),
    ];
    let ts = machine.profile.ipo_period_s;
    let activity: BTreeMap<String, GainActivity> =
        schedule_activity(&gains, &report.search.tuned_axes, ts)
            .into_iter()
            .map(|(axis, a)| (axis.name().to_string(), a))
            .collect();
    if report.gain_activity != activity {
        return Err(FieldError::new(
            "report.gain_activity",
            "is not the activity of the schedule's gains",
        ));
    }
    let floors = heldout::floors_um(&machine);
    let replay = |variant: &heldout::Variant, floor| {
        heldout::case(&machine, variant, prepared.reference_gains, &gains, floor)
    };
    match (&report.held_out, part) {
        (Some(reported), None) => {
            figures.extend(held_out_figures(reported, improvement, &floors, replay)?)
        }
        (None, Some(part)) => {
            for (i, (&reported, &server)) in part.floors_um.iter().zip(&floors).enumerate() {
                if !same_figure(reported, server) {
                    return Err(FieldError::new(
                        format!("held_out_part.floors_um[{i}]"),
                        format!("is {reported}, the server's walk of the setpoints gives {server}"),
                    ));
                }
            }
            figures.extend(held_out_case_figures(
                &part.cases,
                "held_out_part.cases",
                &floors,
                replay,
            )?)
        }
        (Some(_), Some(_)) => {
            return Err(FieldError::new(
                "report.held_out",
                "is the server's to join from the verify's part and the robustness task's replays",
            ))
        }
        (None, None) if beside_robustness => {
            return Err(FieldError::new(
                "held_out_part",
                "is missing: beside a robustness task a verify task replays the schedule on the \
                 first held-out models",
            ))
        }
        (None, None) => {
            return Err(FieldError::new(
                "report.held_out",
                "is missing: a verify task replays the schedule on the held-out models",
            ))
        }
    }
    for (field, reported, simulated) in figures {
        if !same_figure(reported, simulated) {
            return Err(FieldError::new(
                field,
                format!(
                    "is {reported}, the schedule simulated again by the server gives {simulated}"
                ),
            ));
        }
    }
    Ok(Figures::of(
        &machine,
        &problem,
        &gains,
        &reference_run,
        &oga_run,
    ))
}

/// Whether a reported figure is the server's own within [`FIGURE_TOLERANCE`] (relative).
fn same_figure(reported: f64, server: f64) -> bool {
    (reported - server).abs() <= FIGURE_TOLERANCE * server.abs().max(1e-12)
}

/// The held-out figures of a report beside the server's own, as (field, reported, server's):
/// its cases' ([`held_out_case_figures`]) and every summary figure recomputed from the reported
/// cases (the share of what each model allows among them); an error where the models are not
/// the server's.
fn held_out_figures(
    reported: &HeldOut,
    nominal_pct: f64,
    floors: &[f64],
    replay: impl Fn(&heldout::Variant, f64) -> HeldOutCase,
) -> Result<Vec<(String, f64, f64)>, FieldError> {
    let models = heldout::variants();
    if reported.cases.len() != models.len() {
        return Err(FieldError::new(
            "report.held_out.cases",
            format!(
                "has {} cases for the server's {} held-out models",
                reported.cases.len(),
                models.len()
            ),
        ));
    }
    let mut figures =
        held_out_case_figures(&reported.cases, "report.held_out.cases", floors, replay)?;
    let server = heldout::summarize(reported.cases.clone(), nominal_pct);
    if reported.worst_variant != server.worst_variant {
        return Err(FieldError::new(
            "report.held_out.worst_variant",
            format!("is not the worst of its cases, {}", server.worst_variant),
        ));
    }
    let possible = match (
        &reported.worst_share_of_possible,
        &server.worst_share_of_possible,
    ) {
        (Some(r), Some(s)) if r.variant == s.variant => Some((r.share, s.share)),
        (None, None) => None,
        (_, s) => {
            return Err(FieldError::new(
                "report.held_out.worst_share_of_possible",
                format!("is not what its cases give, {s:?}"),
            ))
        }
    };
    figures.extend([
        (
            "report.held_out.nominal_pct".into(),
            reported.nominal_pct,
            server.nominal_pct,
        ),
        (
            "report.held_out.worst_pct".into(),
            reported.worst_pct,
            server.worst_pct,
        ),
        (
            "report.held_out.median_pct".into(),
            reported.median_pct,
            server.median_pct,
        ),
        (
            "report.held_out.worst_share".into(),
            reported.worst_share,
            server.worst_share,
        ),
    ]);
    if let Some((reported, server)) = possible {
        figures.push((
            "report.held_out.worst_share_of_possible.share".into(),
            reported,
            server,
        ));
    }
    Ok(figures)
}

/// The figures of held-out `cases` (the first `cases.len()` models, under `field`) beside the
/// server's own: the first model (the independent simulator) replayed again with `replay`, each
/// case's improvement from its own means and its floor against the server's (`floors`,
/// [`heldout::floors_um`]: a contact walk per lost motion, no replay); an error where the models
/// are not the server's or a floor is missing. The other models' means are taken as reported, as
/// the perturbed models' are (ARCHITECTURE.md, "Trust boundary").
fn held_out_case_figures(
    cases: &[HeldOutCase],
    field: &str,
    floors: &[f64],
    replay: impl Fn(&heldout::Variant, f64) -> HeldOutCase,
) -> Result<Vec<(String, f64, f64)>, FieldError> {
    let models = heldout::variants();
    let names: Vec<&str> = cases.iter().map(|c| c.variant.as_str()).collect();
    let expected: Vec<&str> = models
        .iter()
        .take(cases.len().max(1))
        .map(|v| v.name)
        .collect();
    if names != expected {
        return Err(FieldError::new(
            field,
            format!("are not the server's held-out models {expected:?}"),
        ));
    }
    // The floors first: each case's ceiling is computed from its own.
    for (i, (c, &server)) in cases.iter().zip(floors).enumerate() {
        let at = format!("{field}[{i}].floor_um");
        match c.floor_um {
            None => return Err(FieldError::new(
                at,
                "is missing: the verify task walks the setpoints behind each model's lost motion",
            )),
            Some(floor) if !same_figure(floor, server) => {
                return Err(FieldError::new(
                    at,
                    format!("is {floor}, the server's walk of the setpoints gives {server}"),
                ))
            }
            Some(_) => {}
        }
    }
    let replayed = replay(&models[0], floors[0]);
    let first = &cases[0];
    let mut figures = vec![
        (
            format!("{field}[0].ref_mean_abs_um"),
            first.ref_mean_abs_um,
            replayed.ref_mean_abs_um,
        ),
        (
            format!("{field}[0].oga_mean_abs_um"),
            first.oga_mean_abs_um,
            replayed.oga_mean_abs_um,
        ),
    ];
    for (i, c) in cases.iter().enumerate() {
        let at = |f: &str| format!("{field}[{i}].{f}");
        check_mean(&at("ref_mean_abs_um"), c.ref_mean_abs_um)?;
        check_mean(&at("oga_mean_abs_um"), c.oga_mean_abs_um)?;
        figures.push((
            at("improvement_pct"),
            c.improvement_pct,
            improvement_pct(c.ref_mean_abs_um, c.oga_mean_abs_um),
        ));
    }
    Ok(figures)
}

/// Checks that every offset lies on the lattice of the job's tuned axes (zero on the others) with
/// its gains inside the profile's ranges; `field(i)` names entry `i`.
pub fn check_lattice<'a>(
    problem: &Problem,
    profile: &MachineProfile,
    offsets: impl IntoIterator<Item = &'a PerAxis<Offsets>>,
    field: impl Fn(usize) -> String,
) -> Result<(), FieldError> {
    for (i, o) in offsets.into_iter().enumerate() {
        for axis in Axis::ALL {
            let at = |f: &str| format!("{}.{}{f}", field(i), axis.name());
            if !problem.is_tuned(axis) && o[axis] != [0, 0] {
                return Err(FieldError::new(
                    at(""),
                    "moves an axis the job does not tune",
                ));
            }
            let p = &profile.axes[axis];
            problem
                .gains_at(axis, o[axis])
                .validate_in(p.kp_range, p.kf_range)
                .map_err(|e| FieldError::new(at(""), format!("gives {}", e.message)))?;
        }
    }
    Ok(())
}

/// What the server knows of a task when its result arrives: the job's spec and, once prepared,
/// its prepared artefact (JSON texts, as stored).
pub struct TaskContext {
    pub kind: TaskKind,
    pub spec: String,
    pub prepared: Option<String>,
}

/// Why [`check_delivery`] did not accept a result.
#[derive(Debug)]
pub enum Refusal {
    /// The result does not fit the task: the worker's fault, with the field named.
    Invalid(FieldError),
    /// What the server stored of the job cannot be read: the server's fault, not the worker's
    /// (answered 500, which the worker retries).
    Server(String),
}

/// Runs the checks of [`TaskContext::kind`]'s result that need the engine (see the module docs)
/// and returns what the store keeps: the result as delivered, but for a verification, which
/// gets the job page's plots drawn from the server's own runs ([`VerifyArtifact::plots`]). A
/// result that does not parse passes here unchanged: the store names its field.
pub fn check_delivery(context: &TaskContext, result: String) -> Result<String, Refusal> {
    let corrupt = |what: &str, e: &dyn std::fmt::Display| Refusal::Server(format!("{what}: {e}"));
    let spec = JobSpec::from_json(&context.spec).map_err(|e| corrupt("the job's spec", &e))?;
    let profile = spec.validate().map_err(|e| corrupt("the job's spec", &e))?;
    let prepared = match (&context.prepared, context.kind) {
        (_, TaskKind::Calibrate | TaskKind::Prepare) => None,
        (None, _) => return Err(Refusal::Server("the job is not prepared".into())),
        (Some(text), _) => Some(
            serde_json::from_str::<PreparedArtifact>(text)
                .map_err(|e| corrupt("the prepared artefact", &e))?,
        ),
    };
    let figures = fits(context.kind, &spec, &profile, prepared.as_ref(), &result)
        .map_err(Refusal::Invalid)?;
    let (Some(figures), Some(mut verified)) = (figures, parsed::<VerifyArtifact>(&result)) else {
        return Ok(result);
    };
    let plots = oga_plots::all(&figures).map_err(|e| Refusal::Server(format!("the plots: {e}")))?;
    verified.plots = Some(plots);
    Ok(serde_json::to_string(&verified).expect("verifications serialise"))
}

/// [`check_delivery`] on what the server has read: `prepared` is `Some` for every task but
/// `calibrate` and `prepare`. A verification's are the series of the server's own runs of REF
/// and the schedule, `None` for every other task.
fn fits(
    kind: TaskKind,
    spec: &JobSpec,
    profile: &MachineProfile,
    prepared: Option<&PreparedArtifact>,
    result: &str,
) -> Result<Option<Figures>, FieldError> {
    let problem =
        |p: &PreparedArtifact| Problem::new(profile, &spec.search, &p.tuned, p.reference_gains);
    let prepared = || prepared.expect("read by check_delivery");
    match kind {
        TaskKind::Calibrate => {
            let Some(descent) = parsed::<Descent>(result) else {
                return Ok(None);
            };
            check_descent(profile, &descent)?;
            check_descent_of_spec(spec, profile, &descent)?;
            Ok(None)
        }
        TaskKind::Prepare => {
            let Some(delivered) = parsed::<PreparedArtifact>(result) else {
                return Ok(None);
            };
            check_plan(spec, &delivered.trajectory)?;
            let p = problem(&delivered);
            check_lattice(&p, profile, [&delivered.restart], |_| {
                "result.restart".into()
            })?;
            Ok(None)
        }
        TaskKind::Prepass => {
            let Some(outcome) = parsed::<PrepassOutcome>(result) else {
                return Ok(None);
            };
            let p = problem(prepared());
            check_lattice(&p, profile, [&outcome.restart], |_| "result.restart".into())?;
            Ok(None)
        }
        TaskKind::Segment => {
            let Some(done) = parsed::<SegmentResult>(result) else {
                return Ok(None);
            };
            let prepared = prepared();
            let p = problem(prepared);
            check_lattice(&p, profile, &done.offsets, |i| {
                format!("result.offsets[{i}]")
            })?;
            let safeguarded = is_safeguarded(&prepared.trajectory, &p, &done.segment);
            if done.safeguard.is_some() != safeguarded {
                return Err(FieldError::new(
                    "result.safeguard",
                    if safeguarded {
                        "is missing: a whole piece with a cutting sample carries its safeguard"
                    } else {
                        "is only for a whole piece with a cutting sample (not one at an inner seam)"
                    },
                ));
            }
            Ok(None)
        }
        TaskKind::Verify => {
            let Some(verified) = parsed::<VerifyArtifact>(result) else {
                return Ok(None);
            };
            if verified.plots.is_some() {
                return Err(FieldError::new(
                    "result.plots",
                    "are the server's to draw from its own simulation of the schedule; a worker sends none",
                ));
            }
            let prepared = prepared();
            check_schedule(&verified.schedule, profile, &prepared.trajectory)
                .map_err(|e| e.within("result"))?;
            if verified.report.search.tuned_axes != problem(prepared).tuned() {
                return Err(FieldError::new(
                    "result.report.search.tuned_axes",
                    "are not the axes the job tunes",
                ));
            }
            check_figures(
                spec,
                prepared,
                &verified.schedule,
                &verified.report,
                verified.held_out_part.as_ref(),
                verified.on_models.is_some(),
            )
            .map(Some)
            .map_err(|e| e.within("result"))
        }
        // Means on the perturbed models: checked for shape by the store; replaying them is the
        // robustness task itself (ARCHITECTURE.md, "Trust boundary").
        TaskKind::Reference | TaskKind::Robustness => Ok(None),
    }
}

fn parsed<T: DeserializeOwned>(text: &str) -> Option<T> {
    serde_json::from_str(text).ok()
}

/// A prepared job: a valid trajectory, an axis to tune, a finite REF, and the segments
/// `plan_segments` makes of that trajectory with the spec's options.
pub fn check_prepared(spec: &JobSpec, prepared: &PreparedArtifact) -> Result<(), FieldError> {
    prepared
        .trajectory
        .validate()
        .map_err(|e| e.within("result.trajectory"))?;
    if prepared.tuned.is_empty() {
        return Err(FieldError::new("result.tuned", "names no axis"));
    }
    check_mean("result.ref_mean_abs_um", prepared.ref_mean_abs_um)?;
    let plan = plan_segments(&prepared.trajectory, &spec.search);
    if prepared.segments != plan {
        return Err(FieldError::new(
            "result.segments",
            format!(
                "{} segments differ from the job's plan of {} segments for this trajectory",
                prepared.segments.len(),
                plan.len()
            ),
        ));
    }
    Ok(())
}

/// A descent of this job: it calibrates only axes without reference gains (all of those the job
/// names in `search.axes`), and leaves every other axis at the job's starting gains.
pub fn check_descent_of_spec(
    spec: &JobSpec,
    profile: &MachineProfile,
    descent: &Descent,
) -> Result<(), FieldError> {
    let may = spec.calibrated_axes(spec.search.axes.as_deref().unwrap_or(&Axis::ALL));
    let fits = match &spec.search.axes {
        Some(_) => descent.axes == may,
        None => descent.axes.iter().all(|a| may.contains(a)),
    };
    if !fits {
        return Err(FieldError::new(
            "result.axes",
            format!("are not axes this job calibrates ({may:?})"),
        ));
    }
    let start = spec.start_gains(profile);
    for (axis, g) in descent.gains.iter() {
        if !descent.axes.contains(&axis) && *g != start[axis] {
            return Err(FieldError::new(
                format!("result.gains.{}", axis.name()),
                "must be the job's starting gains: the descent does not calibrate this axis",
            ));
        }
    }
    Ok(())
}

/// A descent delivered for calibrate task `start` of a job whose descents done so far are
/// `others`: its own start, and the axes and windows of the others (every descent of one
/// calibration scores the same windows of the same trajectory).
pub fn check_descent_of_job(
    descent: &Descent,
    start: usize,
    others: &[Descent],
) -> Result<(), FieldError> {
    if descent.start != start {
        return Err(FieldError::new(
            "result.start",
            format!("is {}, the task is descent {start}", descent.start),
        ));
    }
    if let Some(other) = others.first() {
        if descent.axes != other.axes {
            return Err(FieldError::new(
                "result.axes",
                "differ from the axes the job's other descents calibrate",
            ));
        }
        if descent.windows != other.windows {
            return Err(FieldError::new(
                "result.windows",
                "differ from the windows the job's other descents score",
            ));
        }
    }
    Ok(())
}

/// A prepared job of a job that calibrated in calibrate tasks (`descents`, in start order):
/// they calibrated the tuned axes without reference gains; `K*` is the descent
/// [`best_descent`] chooses, as the reference gains and as the calibration; and the calibration
/// counts every descent's evaluations.
pub fn check_joined_calibration(
    spec: &JobSpec,
    prepared: &PreparedArtifact,
    descents: &[Descent],
) -> Result<(), FieldError> {
    let Some(best) = best_descent(descents) else {
        return Ok(());
    };
    if best.axes != spec.calibrated_axes(&prepared.tuned) {
        return Err(FieldError::new(
            "result.tuned",
            "are not the axes the job's descents calibrated, with those given reference gains",
        ));
    }
    if best.axes.is_empty() {
        return match prepared.calibration {
            None => Ok(()),
            Some(_) => Err(FieldError::new(
                "result.calibration",
                "the job's descents calibrate no axis",
            )),
        };
    }
    let Some(calibration) = &prepared.calibration else {
        return Err(FieldError::new(
            "result.calibration",
            "is missing: the job calibrated K* in its calibrate tasks",
        ));
    };
    if calibration.gains != best.gains || prepared.reference_gains != best.gains {
        return Err(FieldError::new(
            "result.calibration.gains",
            format!(
                "are not the gains of descent {}, the best of the job's {} descents",
                best.start,
                descents.len()
            ),
        ));
    }
    let evaluations: usize = descents.iter().map(|d| d.evaluations).sum();
    if calibration.evaluations != evaluations {
        return Err(FieldError::new(
            "result.calibration.evaluations",
            format!(
                "is {}, the job's descents made {evaluations}",
                calibration.evaluations
            ),
        ));
    }
    Ok(())
}

/// A pre-pass of the task's search (`member`, `None` for the job's own) for the prepared job
/// `base`: finite errors, the errors held exactly where the plan rests at the restart point
/// inside cutting, the start [`chosen_start`] chooses and, when that is the first start (`K*`),
/// the job's own restart point; no other search's pre-pass inside.
pub fn check_prepass(
    outcome: &PrepassOutcome,
    member: Option<&str>,
    base: &PreparedArtifact,
) -> Result<(), FieldError> {
    let named = outcome.member.map(|m| m.name());
    if named != member {
        return Err(FieldError::new(
            "result.member",
            format!(
                "is {}, this task is the pre-pass of {}",
                named.unwrap_or("absent"),
                member.unwrap_or("the job's own search")
            ),
        ));
    }
    for (k, &e) in outcome.first_run_um.iter().enumerate() {
        check_mean(&format!("result.first_run_um[{k}]"), e)?;
    }
    for (k, &e) in outcome.held_um.iter().enumerate() {
        check_mean(&format!("result.held_um[{k}]"), e)?;
    }
    let errors = &outcome.first_run_um;
    let held = if rests_inside_cutting(&base.segments) {
        errors.len()
    } else {
        0
    };
    if outcome.held_um.len() != held {
        return Err(FieldError::new(
            "result.held_um",
            format!(
                "has {} errors, the plan needs {held}: one per start where it has anchored seams, \
                 none elsewhere",
                outcome.held_um.len()
            ),
        ));
    }
    if outcome.chosen >= errors.len().max(1)
        || outcome.chosen != chosen_start(errors, &outcome.held_um)
    {
        return Err(FieldError::new(
            "result.chosen",
            format!(
                "is {}, not the eligible start with the lowest of the {} errors scored",
                outcome.chosen,
                errors.len()
            ),
        ));
    }
    if outcome.chosen == 0 && outcome.restart != base.restart {
        return Err(FieldError::new(
            "result.restart",
            "differs from the prepared job's, but the chosen start is the first",
        ));
    }
    if !outcome.members.is_empty() {
        return Err(FieldError::new(
            "result.members",
            "the pre-pass of one search names no other",
        ));
    }
    Ok(())
}

/// A segment result of the task's segment `own`: one offset per sample, the start state at its
/// start, and a finite error exactly when it is a portfolio's search.
pub fn check_segment(own: &SegmentSpec, done: &SegmentResult) -> Result<(), FieldError> {
    if done.segment != *own {
        return Err(FieldError::new(
            "result.segment",
            format!("is not this task's segment ({}…{})", own.start, own.end),
        ));
    }
    let samples = own.end.saturating_sub(own.start);
    if done.offsets.len() != samples {
        return Err(FieldError::new(
            "result.offsets",
            format!(
                "has {} entries for the {samples} samples of the segment",
                done.offsets.len()
            ),
        ));
    }
    if done.error_um.is_some() != own.member.is_some() {
        return Err(FieldError::new(
            "result.error_um",
            "is measured for a portfolio's search, and only for one",
        ));
    }
    if let Some(e) = done.error_um {
        check_mean("result.error_um", e)?;
    }
    if let Some(g) = done.safeguard {
        check_mean("result.safeguard.searched_um", g.searched_um)?;
        check_mean(
            "result.safeguard.holding_reference_um",
            g.holding_reference_um,
        )?;
        if g.fell_back != Safeguard::decides_fallback(g.searched_um, g.holding_reference_um) {
            return Err(FieldError::new(
                "result.safeguard.fell_back",
                "does not follow from its two measures (K* held is kept where it is lower)",
            ));
        }
    }
    if done.start_state.k != own.start {
        return Err(FieldError::new(
            "result.start_state.k",
            format!(
                "is {}, the segment starts at {}",
                done.start_state.k, own.start
            ),
        ));
    }
    Ok(())
}

/// Refuses a mean error (µm) that is not finite or is negative.
fn check_mean(field: &str, e: f64) -> Result<(), FieldError> {
    if e.is_finite() && e >= 0.0 {
        Ok(())
    } else {
        Err(FieldError::new(field, format!("is {e}, not a finite mean")))
    }
}

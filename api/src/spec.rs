//! The job spec: what a client submits.

use oga_engine::axis::Gains;
use oga_engine::axis::{Axis, PerAxis};
use oga_engine::contour::PATH_POINTS_PER_SAMPLE;
use oga_engine::error::FieldError;
use oga_engine::kinematics::Joints;
use oga_engine::plan::{PathTolerance, PlanSummary, Toolpath};
use oga_engine::profile::MachineProfile;
use oga_engine::program::{self, AxisPosition, Program, ProgramFormat, ReadOptions};
use oga_engine::search::{Objective, SearchOptions};
use oga_engine::tool::Tool;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Largest number of IPO samples or tool-path poses a job may carry (the planner's bound).
pub use oga_engine::plan::MAX_SAMPLES;

/// A complete optimisation job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// A name for people, shown in listings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The machine: a built-in profile by name or a whole profile.
    pub machine: MachineSpec,
    /// The cutting tool; may be left out when the trajectory is a program with a `CUTTER/`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<Tool>,
    /// What the machine runs: a CL tool path or a CAM program to plan, or setpoints at `Ts`.
    pub trajectory: TrajectorySpec,
    /// Search options.
    #[serde(default)]
    pub search: SearchOptions,
    /// Gains to use as the reference instead of calibrating `K*` (a shop's current gains); axes
    /// not named keep their profile's default gains when untuned, or are calibrated when tuned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_gains: Option<PartialAxes<Gains>>,
}

/// The machine of a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MachineSpec {
    /// `{"builtin": "mikron-ucp710"}`.
    Builtin(String),
    /// `{"profile": {…}}`: a whole machine profile.
    Profile(Box<MachineProfile>),
}

/// The trajectory of a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum TrajectorySpec {
    /// `{"toolpath": {"blocks": […]}}`: CL poses with programmed feeds, planned by the engine.
    Toolpath(Toolpath),
    /// `{"setpoints": {…}}`: axis positions at `Ts`, as a CNC interpolator emits them.
    Setpoints(SetpointSpec),
    /// `{"program": {"format": "apt", "text": "…"}}`: an APT/CL or G-code program as a CAM
    /// post-processor writes it, read into a tool path and planned.
    Program(ProgramSpec),
}

/// A program inline in the spec, with what the machine's controller would add to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgramSpec {
    /// `apt` (APT/CL data) or `gcode` (ISO G-code, in machine axes or with TCP).
    pub format: ProgramFormat,
    /// The program text.
    pub text: String,
    /// How far the planned path may lie from the programmed points when the program states no
    /// tolerance (`G64 P`, `INTOL`/`OUTTOL`), mm; default
    /// [`PathTolerance::DEFAULT`] (0.01 mm). The controller's smoothing tolerance
    /// (`CYCLE832`, cycle 32, `G64 P`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_tolerance_mm: Option<f64>,
    /// How far the planned tool axis may turn from a programmed one, degrees; default 0.1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation_tolerance_deg: Option<f64>,
    /// G-code words that switch tool-tip control on, besides `G43.4` and `G43.5` (default
    /// `["M428"]`, LinuxCNC's XYZAC configurations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tcp_on: Option<Vec<String>>,
    /// G-code words that switch it off, besides `G49` (default `["M429"]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tcp_off: Option<Vec<String>>,
    /// Work offsets by code (`G54` … `G59`, `G59.1` … `G59.3`), added to the program's
    /// coordinates; a code the program selects and this leaves out is zero.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub work_offsets: BTreeMap<String, AxisPosition>,
    /// Where the machine stands before the program, in machine axes: a first move that leaves
    /// axes out takes them from here. Default: the profile's home.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<AxisPosition>,
}

/// Most TCP words a job names.
pub const MAX_TCP_WORDS: usize = 8;

impl ProgramSpec {
    /// A program with every controller setting at its default.
    pub fn new(format: ProgramFormat, text: String) -> Self {
        ProgramSpec {
            format,
            text,
            path_tolerance_mm: None,
            orientation_tolerance_deg: None,
            tcp_on: None,
            tcp_off: None,
            work_offsets: BTreeMap::new(),
            start: None,
        }
    }

    /// What the reader takes from the job; errors name the field under `trajectory.program`.
    pub fn read_options(&self, profile: &MachineProfile) -> Result<ReadOptions, FieldError> {
        let mut options = ReadOptions::for_profile(profile);
        let words = |field: &str, given: &Option<Vec<String>>, into: &mut Vec<String>| {
            let Some(given) = given else { return Ok(()) };
            if given.len() > MAX_TCP_WORDS {
                return Err(FieldError::new(
                    field,
                    format!("at most {MAX_TCP_WORDS} words, got {}", given.len()),
                ));
            }
            for (i, w) in given.iter().enumerate() {
                let ok = w.len() <= 12
                    && matches!(w.as_bytes().first(), Some(b'M' | b'm'))
                    && w[1..].chars().all(|c| c.is_ascii_digit() || c == '.')
                    && w[1..].chars().any(|c| c.is_ascii_digit());
                if !ok {
                    return Err(FieldError::new(
                        format!("{field}[{i}]"),
                        "must be an M word such as M428",
                    ));
                }
            }
            *into = given.iter().map(|w| canonical_m_word(w)).collect();
            Ok(())
        };
        words("tcp_on", &self.tcp_on, &mut options.tcp_on)?;
        words("tcp_off", &self.tcp_off, &mut options.tcp_off)?;
        if let Some(w) = options.tcp_on.iter().find(|w| options.tcp_off.contains(w)) {
            return Err(FieldError::new(
                "tcp_off",
                format!("{w} cannot switch TCP both on and off"),
            ));
        }
        for (code, offset) in &self.work_offsets {
            if !WORK_OFFSET_CODES.contains(&code.as_str()) {
                return Err(FieldError::new(
                    "work_offsets",
                    format!(
                        "`{}` is not a work offset; give G54 … G59, G59.1 … G59.3",
                        oga_engine::program::quoted(code)
                    ),
                ));
            }
            offset
                .validate()
                .map_err(|e| e.within(&format!("work_offsets.{code}")))?;
        }
        options.work_offsets = self.work_offsets.clone();
        if let Some(start) = &self.start {
            start.validate().map_err(|e| e.within("start"))?;
            options.start = start.joints();
        }
        Ok(options)
    }

    /// The tolerance the path is planned within: the program's stated one (held within
    /// [`PathTolerance::POSITION_RANGE_MM`]), else the job's, else the default; the orientation
    /// tolerance the job's or the default.
    pub fn tolerance(&self, stated_mm: Option<f64>) -> Result<PathTolerance, FieldError> {
        let [lo, hi] = PathTolerance::POSITION_RANGE_MM;
        let tolerance = PathTolerance {
            position_mm: match stated_mm {
                Some(t) => t.clamp(lo, hi),
                None => self
                    .path_tolerance_mm
                    .unwrap_or(PathTolerance::DEFAULT.position_mm),
            },
            orientation_deg: self
                .orientation_tolerance_deg
                .unwrap_or(PathTolerance::DEFAULT.orientation_deg),
        };
        tolerance.validate().map_err(|e| {
            let field = match e.field.as_str() {
                "position_mm" => "path_tolerance_mm",
                _ => "orientation_tolerance_deg",
            };
            FieldError::new(field, e.message)
        })?;
        Ok(tolerance)
    }
}

/// The work offsets a G-code program can select.
pub const WORK_OFFSET_CODES: [&str; 9] = [
    "G54", "G55", "G56", "G57", "G58", "G59", "G59.1", "G59.2", "G59.3",
];

/// `m428` → `M428`, `M0428` → `M428`: the form the reader compares.
fn canonical_m_word(w: &str) -> String {
    let digits = w[1..].trim_start_matches('0');
    let digits = if digits.is_empty() || digits.starts_with('.') {
        format!("0{digits}")
    } else {
        digits.to_string()
    };
    format!("M{digits}")
}

/// Axis setpoints sampled at the profile's `Ts`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetpointSpec {
    /// `[X, Y, Z, A, C]` per sample: mm for X Y Z, rad for A C.
    pub samples: Vec<Joints>,
    /// Cutting flag per sample; every sample cuts when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cutting: Option<Vec<bool>>,
}

/// Some axes' values, as an object with optional keys `x y z a c`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, bound(deserialize = "T: Deserialize<'de>"))]
pub struct PartialAxes<T> {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<T>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<T>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z: Option<T>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<T>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<T>,
}

impl<T: Copy> PartialAxes<T> {
    pub fn get(&self, axis: Axis) -> Option<T> {
        match axis {
            Axis::X => self.x,
            Axis::Y => self.y,
            Axis::Z => self.z,
            Axis::A => self.a,
            Axis::C => self.c,
        }
    }

    /// Every axis's value, where given, else `fallback`'s.
    pub fn or(&self, fallback: &PerAxis<T>) -> PerAxis<T> {
        PerAxis::from_fn(|a| self.get(a).unwrap_or(fallback[a]))
    }

    /// Builds the object from complete per-axis values.
    pub fn from_all(values: &PerAxis<T>) -> Self {
        PartialAxes {
            x: Some(values.x),
            y: Some(values.y),
            z: Some(values.z),
            a: Some(values.a),
            c: Some(values.c),
        }
    }
}

/// What [`JobSpec::prepare`] makes of a spec.
#[derive(Clone, Debug)]
pub struct PreparedSpec {
    pub tool: Tool,
    pub trajectory: oga_engine::trajectory::Trajectory,
    /// What the reader applied and ignored, when the trajectory is a program.
    pub program: Option<program::Notes>,
    /// What the planner made of the tool path; `None` for setpoints given directly.
    pub plan: Option<PlanSummary>,
}

/// The JSON of a job whose trajectory is a program: `rest` (the other fields of a spec; the
/// built-in machine alone when `None`) with `trajectory` set to the program, replacing any
/// trajectory `rest` has.
pub fn program_job_json(
    rest: Option<serde_json::Map<String, serde_json::Value>>,
    format: ProgramFormat,
    text: String,
) -> serde_json::Value {
    let mut object = rest.unwrap_or_else(|| {
        serde_json::Map::from_iter([(
            "machine".to_string(),
            serde_json::json!({ "builtin": oga_engine::profile::MIKRON_UCP710 }),
        )])
    });
    let program = TrajectorySpec::Program(ProgramSpec::new(format, text));
    object.insert(
        "trajectory".into(),
        serde_json::to_value(program).expect("specs serialise"),
    );
    serde_json::Value::Object(object)
}

impl JobSpec {
    /// Parses a job spec from JSON text; a malformed document's error names the field path.
    pub fn from_json(text: &str) -> Result<JobSpec, FieldError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: JobSpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let field = if path == "." || path.is_empty() {
                "body".to_string()
            } else {
                path
            };
            FieldError::new(field, e.into_inner().to_string())
        })?;
        Ok(spec)
    }

    /// The machine profile, resolved and validated.
    pub fn machine_profile(&self) -> Result<MachineProfile, FieldError> {
        let profile = match &self.machine {
            MachineSpec::Builtin(name) => MachineProfile::builtin(name).ok_or_else(|| {
                FieldError::new(
                    "machine.builtin",
                    format!(
                        "unknown machine `{name}`; built-in: {}",
                        oga_engine::profile::MIKRON_UCP710
                    ),
                )
            })?,
            MachineSpec::Profile(p) => {
                p.validate().map_err(|e| e.within("machine.profile"))?;
                // A whole profile must keep every KP range inside its stability bound
                // (docs/model.md §4); refused here, at submit, rather than when a worker calibrates it.
                oga_engine::stability::check_ranges(p, &Axis::ALL)
                    .map_err(|e| e.within("machine.profile"))?;
                (**p).clone()
            }
        };
        Ok(profile)
    }

    /// Checks every value of the spec; the error names the field.
    pub fn validate(&self) -> Result<MachineProfile, FieldError> {
        let profile = self.machine_profile()?;
        if let Some(name) = &self.name {
            if name.len() > 200 {
                return Err(FieldError::new("name", "must be at most 200 characters"));
            }
        }
        let program = self.program(&profile)?;
        self.tool_with(program.as_ref().and_then(|p| p.tool))?;
        let ts = profile.ipo_period_s;
        match &self.trajectory {
            TrajectorySpec::Toolpath(tp) => validate_toolpath(tp, ts, "trajectory.toolpath")?,
            TrajectorySpec::Program(_) => {
                let program = program.expect("a program trajectory");
                validate_toolpath(&program.toolpath, ts, "trajectory.program")?;
            }
            TrajectorySpec::Setpoints(sp) => {
                let at = |f: &str| format!("trajectory.setpoints.{f}");
                if sp.samples.len() < 2 {
                    return Err(FieldError::new(at("samples"), "needs at least two samples"));
                }
                if sp.samples.len() > MAX_SAMPLES {
                    return Err(FieldError::new(
                        at("samples"),
                        format!(
                            "{} samples exceed the limit of {MAX_SAMPLES}",
                            sp.samples.len()
                        ),
                    ));
                }
                if let Some(c) = &sp.cutting {
                    if c.len() != sp.samples.len() {
                        return Err(FieldError::new(
                            at("cutting"),
                            format!("has {} flags for {} samples", c.len(), sp.samples.len()),
                        ));
                    }
                }
                for (k, q) in sp.samples.iter().enumerate() {
                    if let Some(v) = q.iter().find(|v| !v.is_finite()) {
                        return Err(FieldError::new(
                            at(&format!("samples[{k}]")),
                            format!("values must be finite numbers, got {v}"),
                        ));
                    }
                    let bound = oga_engine::axis::MAX_COORDINATE_MM;
                    if let Some(v) = q.iter().find(|v| v.abs() > bound) {
                        return Err(FieldError::new(
                            at(&format!("samples[{k}]")),
                            format!("{v} lies beyond ±{bound}"),
                        ));
                    }
                }
            }
        }
        self.search.validate().map_err(|e| e.within("search"))?;
        if let (TrajectorySpec::Setpoints(_), Some(members)) =
            (&self.trajectory, &self.search.members)
        {
            if let Some(i) = members.iter().position(|m| m.is_chords()) {
                return Err(FieldError::new(
                    format!("search.members[{i}]"),
                    format!(
                        "`{}` searches against the chords where the job measures against the \
                         planned path, but setpoints given directly have none; name it without \
                         `_chords`",
                        members[i].name()
                    ),
                ));
            }
        }
        if let Some(gains) = &self.reference_gains {
            for axis in Axis::ALL {
                if let Some(g) = gains.get(axis) {
                    let p = &profile.axes[axis];
                    g.validate_in(p.kp_range, p.kf_range)
                        .map_err(|e| e.within(&format!("reference_gains.{}", axis.name())))?;
                }
            }
        }
        Ok(profile)
    }
}

/// Checks a tool path, its size and the duration of its motion at `ts`.
fn validate_toolpath(tp: &Toolpath, ts: f64, field: &str) -> Result<(), FieldError> {
    tp.validate_for(ts).map_err(|e| e.within(field))?;
    let poses: usize = tp.blocks.iter().map(|b| b.poses.len()).sum();
    if poses > MAX_SAMPLES {
        return Err(FieldError::new(
            format!("{field}.blocks"),
            format!("{poses} poses exceed the limit of {MAX_SAMPLES}"),
        ));
    }
    Ok(())
}

impl JobSpec {
    /// The program of the trajectory, read for `profile`; `None` for other trajectories.
    /// The tool path is planned within the tolerance the program states or the job gives
    /// (docs/model.md §10, "Programs as posts write them").
    fn program(&self, profile: &MachineProfile) -> Result<Option<Program>, FieldError> {
        let TrajectorySpec::Program(p) = &self.trajectory else {
            return Ok(None);
        };
        let field = "trajectory.program";
        let options = p.read_options(profile).map_err(|e| e.within(field))?;
        let mut program = program::parse_with(p.format, &p.text, profile, &options)
            .map_err(|e| e.in_field("trajectory.program.text"))?;
        program.toolpath.tolerance = Some(
            p.tolerance(program.notes.tolerance_mm)
                .map_err(|e| e.within(field))?,
        );
        Ok(Some(program))
    }

    /// The cutting tool: the spec's, else the program's `CUTTER/`; refused when both are given
    /// and differ, or when neither is.
    pub fn tool(&self, profile: &MachineProfile) -> Result<Tool, FieldError> {
        self.tool_with(self.program(profile)?.and_then(|p| p.tool))
    }

    fn tool_with(&self, from_program: Option<Tool>) -> Result<Tool, FieldError> {
        let tool = match (self.tool, from_program) {
            (Some(given), Some(cutter)) if given != cutter => {
                return Err(FieldError::new(
                    "tool",
                    format!(
                    "differs from the program's CUTTER/ ({cutter:?}); give one or make them agree"
                ),
                ))
            }
            (Some(tool), _) | (None, Some(tool)) => tool,
            (None, None) => {
                return Err(FieldError::new(
                    "tool",
                    "is required (or a CUTTER/ statement in an APT program)",
                ))
            }
        };
        tool.validate().map_err(|e| e.within("tool"))?;
        Ok(tool)
    }

    /// The trajectory at `Ts`: the tool path (given or read from the program) planned on
    /// `profile`, or the setpoints as given, each followed by the settling tail.
    pub fn prepare_trajectory(
        &self,
        profile: &MachineProfile,
    ) -> Result<oga_engine::trajectory::Trajectory, FieldError> {
        self.trajectory_with(self.program(profile)?, profile)
            .map(|(t, _)| t)
    }

    /// The machine a job is searched and measured on, with `trajectory` (planned from this spec):
    /// the window of Eq. 13 from the search options, and `ε_C` measured against the planned
    /// path when `search.objective` is `path` and the trajectory has one. Every process that
    /// simulates the job (prepare, each segment, verify, the server's checks) builds it here.
    pub fn machine(
        &self,
        profile: MachineProfile,
        tool: Tool,
        trajectory: oga_engine::trajectory::Trajectory,
    ) -> Result<oga_engine::trajectory::Machine, FieldError> {
        let window = oga_engine::contour::Window {
            behind: self.search.n_b,
            ahead: self.search.horizon,
        };
        let path = match self.search.objective {
            Objective::Chords => None,
            Objective::Path => self.dense_path(&profile, PATH_POINTS_PER_SAMPLE)?,
        };
        let machine = oga_engine::trajectory::Machine::new(profile, tool, window, trajectory);
        Ok(match path {
            Some(path) => machine.measured_against(path),
            None => machine,
        })
    }

    /// The planned path at `per_sample` points per IPO sample ([`oga_engine::plan::dense_path`]);
    /// `None` for setpoints given directly, which have no path between their samples.
    pub fn dense_path(
        &self,
        profile: &MachineProfile,
        per_sample: usize,
    ) -> Result<Option<Vec<oga_engine::kinematics::Joints>>, FieldError> {
        let toolpath = match (&self.trajectory, self.program(profile)?) {
            (TrajectorySpec::Toolpath(tp), _) => tp.clone(),
            (TrajectorySpec::Program(_), Some(program)) => program.toolpath,
            _ => return Ok(None),
        };
        oga_engine::plan::dense_path(profile, &toolpath, per_sample).map(Some)
    }

    /// The gains every axis starts from: the reference gains given, the profile's default
    /// gains for the others. The calibration of `K*` starts here, and leaves the axes it does
    /// not calibrate here.
    pub fn start_gains(&self, profile: &MachineProfile) -> PerAxis<Gains> {
        let defaults = profile.axes.map(|_, p| p.default_gains);
        self.reference_gains.map_or(defaults, |g| g.or(&defaults))
    }

    /// The descents of the calibration of `K*` of a job that tunes `tuned`, each a `calibrate`
    /// task (docs/model.md §9): `1 + search.calibration_starts` when a tuned axis has no
    /// reference gains, else 0 (`K*` is given).
    pub fn calibration_descents(&self, tuned: &[Axis]) -> usize {
        if self.calibrated_axes(tuned).is_empty() {
            0
        } else {
            1 + self.search.calibration_starts
        }
    }

    /// The axes the calibration of `K*` of a job that tunes `tuned` calibrates: the tuned axes
    /// without reference gains, sorted, each once.
    pub fn calibrated_axes(&self, tuned: &[Axis]) -> Vec<Axis> {
        let mut axes: Vec<Axis> = tuned
            .iter()
            .copied()
            .filter(|&a| self.reference_gains.and_then(|g| g.get(a)).is_none())
            .collect();
        axes.sort();
        axes.dedup();
        axes
    }

    /// [`JobSpec::calibration_descents`] before the job is planned, on the axes `search.axes`
    /// names, else on every axis: the axes a job tunes by default are those that move while
    /// cutting, which only planning tells, and the server does not plan at submission. A job
    /// whose moving axes all have reference gains then runs its descents on no axis (each
    /// ends where it starts, in one evaluation); name `search.axes` to skip them.
    pub fn calibration_descents_at_submission(&self) -> usize {
        self.calibration_descents(self.search.axes.as_deref().unwrap_or(&Axis::ALL))
    }

    /// The tool, and what the reader noted of the program (`None` for other trajectories),
    /// reading a program once.
    pub fn tool_and_notes(
        &self,
        profile: &MachineProfile,
    ) -> Result<(Tool, Option<program::Notes>), FieldError> {
        let program = self.program(profile)?;
        let tool = self.tool_with(program.as_ref().and_then(|p| p.tool))?;
        Ok((tool, program.map(|p| p.notes)))
    }

    /// The tool, the trajectory at `Ts` ([`JobSpec::tool`], [`JobSpec::prepare_trajectory`]) and
    /// the program's notes, reading a program once.
    pub fn prepare(&self, profile: &MachineProfile) -> Result<PreparedSpec, FieldError> {
        let program = self.program(profile)?;
        let tool = self.tool_with(program.as_ref().and_then(|p| p.tool))?;
        let notes = program.as_ref().map(|p| p.notes.clone());
        let (trajectory, plan) = self.trajectory_with(program, profile)?;
        Ok(PreparedSpec {
            tool,
            trajectory,
            program: notes,
            plan,
        })
    }

    /// The trajectory and what the planner made of it, with `program` the one
    /// [`JobSpec::program`] read.
    fn trajectory_with(
        &self,
        program: Option<Program>,
        profile: &MachineProfile,
    ) -> Result<(oga_engine::trajectory::Trajectory, Option<PlanSummary>), FieldError> {
        use oga_engine::trajectory::Trajectory;
        let planned = |tp: &Toolpath, field: &str| {
            oga_engine::plan::plan(profile, tp)
                .map(|mut p| {
                    let summary = std::mem::take(&mut p.summary);
                    (Trajectory::from_plan(p), Some(summary))
                })
                .map_err(|e| e.within(field))
        };
        match (&self.trajectory, program) {
            (TrajectorySpec::Toolpath(tp), _) => planned(tp, "trajectory.toolpath"),
            (TrajectorySpec::Program(_), Some(program)) => {
                planned(&program.toolpath, "trajectory.program")
            }
            (TrajectorySpec::Program(_), None) => unreachable!("a program trajectory is read"),
            (TrajectorySpec::Setpoints(sp), _) => {
                let cutting = sp
                    .cutting
                    .clone()
                    .unwrap_or_else(|| vec![true; sp.samples.len()]);
                Ok((
                    Trajectory::from_setpoints(sp.samples.clone(), cutting),
                    None,
                ))
            }
        }
    }
}

impl JobSpec {
    /// The complete job spec of the `wave` benchmark with `passes` passes (docs/model.md §11).
    pub fn wave_example(passes: usize) -> JobSpec {
        use oga_engine::wave::{self, WaveOptions};
        let options = WaveOptions {
            passes,
            ..WaveOptions::default()
        };
        Self::benchmark(
            format!("wave --passes {passes}"),
            wave::tool(&options),
            wave::toolpath(&options),
        )
    }

    /// The complete job spec of the five-axis `cone` benchmark with `contours` contours
    /// (docs/model.md §11).
    pub fn cone_example(contours: usize) -> JobSpec {
        use oga_engine::cone::{self, ConeOptions};
        let options = ConeOptions {
            contours,
            ..ConeOptions::default()
        };
        Self::benchmark(
            format!("cone --passes {contours}"),
            cone::tool(&options),
            cone::toolpath(&options),
        )
    }

    /// A benchmark part on the built-in machine with the default search.
    fn benchmark(name: String, tool: Tool, toolpath: Toolpath) -> JobSpec {
        JobSpec {
            name: Some(name),
            machine: MachineSpec::Builtin(oga_engine::profile::MIKRON_UCP710.to_string()),
            tool: Some(tool),
            trajectory: TrajectorySpec::Toolpath(toolpath),
            search: SearchOptions::default(),
            reference_gains: None,
        }
    }
}

//! The job spec: what a client submits.

use oga_engine::axis::{Axis, PerAxis};
use oga_engine::drive::Gains;
use oga_engine::kinematics::Joints;
use oga_engine::plan::Toolpath;
use oga_engine::profile::{FieldError, MachineProfile};
use oga_engine::program::{self, Program, ProgramFormat};
use oga_engine::search::SearchOptions;
use oga_engine::tool::Tool;
use serde::{Deserialize, Serialize};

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

/// A program inline in the spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgramSpec {
    /// `apt` (APT/CL data) or `gcode` (ISO G-code in machine axes).
    pub format: ProgramFormat,
    /// The program text.
    pub text: String,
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
    let program = TrajectorySpec::Program(ProgramSpec { format, text });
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
                // A whole profile must keep every KP range inside its stability bound (DESIGN
                // §4); refused here, at submit, rather than when a worker calibrates it.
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
                    let bound = oga_engine::plan::MAX_COORDINATE_MM;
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
    fn program(&self, profile: &MachineProfile) -> Result<Option<Program>, FieldError> {
        match &self.trajectory {
            TrajectorySpec::Program(p) => program::parse(p.format, &p.text, profile)
                .map(Some)
                .map_err(|e| e.in_field("trajectory.program.text")),
            _ => Ok(None),
        }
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
        Ok(PreparedSpec {
            tool,
            trajectory: self.trajectory_with(program, profile)?,
            program: notes,
        })
    }

    /// The trajectory, with `program` the one [`JobSpec::program`] read.
    fn trajectory_with(
        &self,
        program: Option<Program>,
        profile: &MachineProfile,
    ) -> Result<oga_engine::trajectory::Trajectory, FieldError> {
        use oga_engine::trajectory::Trajectory;
        match (&self.trajectory, program) {
            (TrajectorySpec::Toolpath(tp), _) => oga_engine::plan::plan(profile, tp)
                .map(Trajectory::from_plan)
                .map_err(|e| e.within("trajectory.toolpath")),
            (TrajectorySpec::Program(_), Some(program)) => {
                oga_engine::plan::plan(profile, &program.toolpath)
                    .map(Trajectory::from_plan)
                    .map_err(|e| e.within("trajectory.program"))
            }
            (TrajectorySpec::Program(_), None) => unreachable!("a program trajectory is read"),
            (TrajectorySpec::Setpoints(sp), _) => {
                let cutting = sp
                    .cutting
                    .clone()
                    .unwrap_or_else(|| vec![true; sp.samples.len()]);
                Ok(Trajectory::from_setpoints(sp.samples.clone(), cutting))
            }
        }
    }
}

impl JobSpec {
    /// The complete job spec of the `wave` benchmark with `passes` passes (DESIGN §11).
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
    /// (DESIGN §11).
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

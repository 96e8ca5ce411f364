//! A prepared trajectory (setpoints at `Ts` with cutting flags), its reference path, and the
//! simulation of the whole machine along it with a gain schedule.

use crate::axis::Gains;
use crate::axis::{Axis, PerAxis};
use crate::contour::{
    evaluate, DenseReference, ErrorSummary, ReferencePath, RunErrors, Window,
    PATH_POINTS_PER_SAMPLE,
};
use crate::drive::{DriveParams, DriveSample, DriveState};
use crate::error::FieldError;
use crate::kinematics::Joints;
use crate::plan::PlannedTrajectory;
use crate::profile::MachineProfile;
use crate::search::Objective;
use crate::tool::Tool;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::sync::OnceLock;

/// Samples at rest appended after the planned motion so the drives settle inside the run.
pub const SETTLE_SAMPLES: usize = 25;

/// Axis setpoints per IPO sample, as a CNC interpolator emits them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    /// `[X, Y, Z, A, C]` per sample (mm, rad). Sample 0 is the start at rest.
    pub setpoints: Vec<Joints>,
    /// Whether each sample cuts; only cutting samples count in the contour error.
    pub cutting: Vec<bool>,
    /// Programmed feed of each sample, mm/s (0 where unknown).
    pub programmed_feed_mm_s: Vec<f64>,
}

impl Trajectory {
    /// The planner's output followed by [`SETTLE_SAMPLES`] non-cutting samples at rest.
    pub fn from_plan(plan: PlannedTrajectory) -> Self {
        let mut t = Trajectory {
            setpoints: plan.setpoints,
            cutting: plan.cutting,
            programmed_feed_mm_s: plan.programmed_feed_mm_s,
        };
        t.append_settling();
        t
    }

    /// Setpoints given directly (already at `Ts`), with the same settling tail.
    pub fn from_setpoints(setpoints: Vec<Joints>, cutting: Vec<bool>) -> Self {
        let n = setpoints.len();
        let mut t = Trajectory {
            setpoints,
            cutting,
            programmed_feed_mm_s: vec![0.0; n],
        };
        t.append_settling();
        t
    }

    fn append_settling(&mut self) {
        if let Some(&last) = self.setpoints.last() {
            for _ in 0..SETTLE_SAMPLES {
                self.setpoints.push(last);
                self.cutting.push(false);
                self.programmed_feed_mm_s.push(0.0);
            }
        }
    }

    pub fn len(&self) -> usize {
        self.setpoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.setpoints.is_empty()
    }

    /// The cutting runs, in sample order: each a maximal range of consecutive cutting samples.
    pub fn cutting_runs(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        let cutting = &self.cutting;
        let mut k = 0;
        std::iter::from_fn(move || {
            let start = k + cutting.get(k..)?.iter().position(|&c| c)?;
            let len = cutting[start..].iter().take_while(|&&c| c).count();
            k = start + len;
            Some(start..k)
        })
    }

    /// The first cutting run; `None` when nothing cuts.
    pub fn first_cutting_run(&self) -> Option<Range<usize>> {
        self.cutting_runs().next()
    }

    /// Setpoints of one axis.
    pub fn axis(&self, axis: Axis) -> Vec<f64> {
        self.setpoints.iter().map(|q| q[axis.index()]).collect()
    }

    /// Checks lengths and values; the error names the field and sample.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.setpoints.len() < 2 {
            return Err(FieldError::new("setpoints", "needs at least two samples"));
        }
        if self.cutting.len() != self.setpoints.len() {
            return Err(FieldError::new(
                "cutting",
                format!(
                    "has {} flags for {} setpoints",
                    self.cutting.len(),
                    self.setpoints.len()
                ),
            ));
        }
        for (k, q) in self.setpoints.iter().enumerate() {
            if let Some(v) = q.iter().find(|v| !v.is_finite()) {
                return Err(FieldError::new(
                    format!("setpoints[{k}]"),
                    format!("values must be finite numbers, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// A machine ready to simulate one trajectory: drives, tool, reference path, error window.
#[derive(Debug)]
pub struct Machine {
    pub profile: MachineProfile,
    pub drives: PerAxis<DriveParams>,
    pub tool: Tool,
    pub window: Window,
    pub trajectory: Trajectory,
    pub reference: ReferencePath,
    /// This machine measured against the chords, built on first use ([`Machine::measuring`])
    /// from the fields as they are then; a clone starts without it, so a copy whose drives or
    /// path are changed builds its own.
    chords: OnceLock<Box<Machine>>,
}

impl Clone for Machine {
    fn clone(&self) -> Self {
        Machine {
            profile: self.profile.clone(),
            drives: self.drives,
            tool: self.tool,
            window: self.window,
            trajectory: self.trajectory.clone(),
            reference: self.reference.clone(),
            chords: OnceLock::new(),
        }
    }
}

impl Machine {
    pub fn new(
        profile: MachineProfile,
        tool: Tool,
        window: Window,
        trajectory: Trajectory,
    ) -> Self {
        let drives = PerAxis::from_fn(|a| DriveParams::new(&profile, a));
        let reference = ReferencePath::new(profile.table_height_mm, &tool, &trajectory.setpoints);
        Machine {
            profile,
            drives,
            tool,
            window,
            trajectory,
            reference,
            chords: OnceLock::new(),
        }
    }

    /// This machine with `ε_C` measured against `path`, the planned path at
    /// [`PATH_POINTS_PER_SAMPLE`] points per sample ([`crate::plan::dense_path`]), instead of the
    /// 6 ms chords of its setpoints (`objective: path`).
    pub fn measured_against(mut self, path: Vec<Joints>) -> Self {
        let dense = DenseReference::new(
            self.profile.table_height_mm,
            &self.tool,
            path,
            PATH_POINTS_PER_SAMPLE,
            self.trajectory.len(),
        );
        self.reference = self.reference.measured_against(&dense);
        self.chords = OnceLock::new();
        self
    }

    /// What a search measures `ε_C` against, as `objective` names it: this machine, or its copy
    /// measured against the 6 ms chords where `objective` is `chords` and this machine measures
    /// against the path (a portfolio's `…_chords` members), built on first use and kept.
    /// Setpoints given directly have no path, so a machine without one serves both.
    pub fn measuring(&self, objective: Objective) -> &Machine {
        if objective == Objective::Chords && self.reference.is_measured_against_path() {
            self.chords.get_or_init(|| {
                Box::new(Machine {
                    profile: self.profile.clone(),
                    drives: self.drives,
                    tool: self.tool,
                    window: self.window,
                    trajectory: self.trajectory.clone(),
                    reference: self.reference.against_chords(),
                    chords: OnceLock::new(),
                })
            })
        } else {
            self
        }
    }

    /// Every drive at rest at the first setpoint.
    pub fn initial_states(&self) -> PerAxis<DriveState> {
        let q0 = self.trajectory.setpoints[0];
        PerAxis::from_fn(|a| self.drives[a].at_rest(q0[a.index()]))
    }

    /// Simulates the whole trajectory; `gains(k)` gives the gains of every axis for the IPO
    /// interval that ends at sample `k` (k ≥ 1).
    pub fn simulate(&self, gains: impl Fn(usize) -> PerAxis<Gains>) -> Run {
        let n = self.trajectory.len();
        let states = self.initial_states();
        let mut samples = PerAxis::from_fn(|a| {
            let mut v = Vec::with_capacity(n);
            v.push(DriveSample {
                position: self.trajectory.setpoints[0][a.index()],
                current: states[a].current,
                ..DriveSample::default()
            });
            v
        });
        let mut states = states;
        for k in 1..n {
            let g = gains(k);
            for axis in Axis::ALL {
                let q = self.trajectory.setpoints[k][axis.index()];
                let s = self.drives[axis].step(&mut states[axis], q, g[axis]);
                samples[axis].push(s);
            }
        }
        self.run_of(samples)
    }

    /// The run whose drives gave `samples` (one per setpoint on every axis): the joint
    /// positions and their errors against the reference.
    pub fn run_of(&self, samples: PerAxis<Vec<DriveSample>>) -> Run {
        let n = self.trajectory.len();
        let positions: Vec<Joints> = (0..n)
            .map(|k| Axis::ALL.map(|a| samples[a][k].position))
            .collect();
        let errors = evaluate(
            &self.reference,
            self.profile.table_height_mm,
            &self.tool,
            &positions,
            self.window,
        );
        Run {
            samples,
            positions,
            errors,
        }
    }

    /// Simulates the whole trajectory with constant gains.
    pub fn simulate_constant(&self, gains: PerAxis<Gains>) -> Run {
        self.simulate(|_| gains)
    }
}

/// A simulated run of the whole trajectory.
#[derive(Clone, Debug)]
pub struct Run {
    /// Per axis, per IPO sample.
    pub samples: PerAxis<Vec<DriveSample>>,
    /// Simulated joint positions per sample.
    pub positions: Vec<Joints>,
    /// Errors against the reference.
    pub errors: RunErrors,
}

impl Run {
    /// Summary of `|ε_C|` over the cutting samples.
    pub fn contour_summary(&self, cutting: &[bool]) -> ErrorSummary {
        ErrorSummary::of(&self.errors.eps_c, cutting)
    }
}

impl Trajectory {
    /// Axes whose setpoints move from one cutting sample to the next (the default tuned axes).
    /// An axis that only moves between cuts, like X stepping over between passes, is not one:
    /// its gains cannot change the contour error, which counts on cutting samples only.
    pub fn moving_axes(&self) -> Vec<Axis> {
        Axis::ALL
            .into_iter()
            .filter(|a| {
                let i = a.index();
                (1..self.len()).any(|k| {
                    self.cutting[k]
                        && self.cutting[k - 1]
                        && (self.setpoints[k][i] - self.setpoints[k - 1][i]).abs() > 1e-12
                })
            })
            .collect()
    }

    /// Duration of the trajectory, s.
    pub fn duration_s(&self, ts: f64) -> f64 {
        (self.len().saturating_sub(1)) as f64 * ts
    }
}

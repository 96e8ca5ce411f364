//! The per-sample series of a finished job that the paper's plots show (Figs. 7b, 9–12): contour
//! error of REF and OGA along the path, planned feed, each tuned axis's gain schedule, and its
//! simulated velocity, acceleration, jerk, motor current and current change with their limits.
//!
//! The worker's verify task computes them from the true stitched run; the server stores them
//! beside the report and draws the job page from them; `oga-worker run --plots` draws the same.
//! Series are `f32`: plots need no more, and a 10-pass part stays a few MB. A server does not
//! store them: it draws a job's [`Plot`]s from them once, when it checks the verification, and
//! keeps the drawings, whose size does not grow with the part.

use oga_engine::axis::Axis;
use oga_engine::search::Problem;
use oga_engine::search::Schedule;
use oga_engine::trajectory::{Machine, Run};
use serde::{Deserialize, Serialize};

/// One drawn plot of a job (`oga_plots`), as the server stores it for the job page.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plot {
    /// File stem, e.g. `contour-error`, `gains-y`.
    pub name: String,
    /// Title, shown in the SVG and beside it.
    pub title: String,
    /// The SVG document.
    pub svg: String,
}

/// Everything a job page plots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Figures {
    /// IPO period `Ts`, s.
    pub ipo_period_s: f64,
    /// Arc length of the reference tool tip at each sample, mm.
    pub s_mm: Vec<f32>,
    /// Whether each sample cuts (only cutting samples count in the contour error).
    pub cutting: Vec<bool>,
    /// Signed contour error `ε_C` of REF (constant `K*`), µm.
    pub eps_c_ref_um: Vec<f32>,
    /// Signed contour error `ε_C` of OGA (the schedule), µm.
    pub eps_c_oga_um: Vec<f32>,
    /// Programmed tool-tip feed, mm/s.
    pub feed_programmed_mm_s: Vec<f32>,
    /// Planned tool-tip feed `Δs/Ts`, mm/s.
    pub feed_planned_mm_s: Vec<f32>,
    /// The tuned axes, in axis order.
    pub axes: Vec<AxisFigures>,
}

/// One tuned axis: its schedule and its simulated drive quantities under OGA.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisFigures {
    pub axis: Axis,
    /// `mm` or `rad`: the unit of position for this axis.
    pub unit: String,
    /// `KP` per sample, (m/min)/mm or (rad/min)/mrad.
    pub kp: Vec<f32>,
    /// `KF` per sample, dimensionless.
    pub kf: Vec<f32>,
    /// Velocity, unit/s.
    pub velocity: Vec<f32>,
    /// Acceleration, unit/s².
    pub acceleration: Vec<f32>,
    /// Jerk, unit/s³.
    pub jerk: Vec<f32>,
    /// Motor current, A.
    pub current_a: Vec<f32>,
    /// Change of motor current over one IPO sample, A.
    pub current_change_a: Vec<f32>,
    /// Limits `[V, A, J, I_max, k0·I_n]` in the units above.
    pub limits: [f64; 5],
}

impl Figures {
    /// The figures of a verified job: `reference` is the REF run, `oga` the run of `schedule`.
    pub fn of(
        machine: &Machine,
        problem: &Problem,
        schedule: &Schedule,
        reference: &Run,
        oga: &Run,
    ) -> Figures {
        let ts = machine.profile.ipo_period_s;
        let s = &machine.reference.s_mm;
        let um = |v: &[f64]| v.iter().map(|e| (e * 1000.0) as f32).collect();
        let planned = (0..s.len())
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    ((s[k] - s[k - 1]) / ts) as f32
                }
            })
            .collect();
        let axes = problem
            .tuned()
            .iter()
            .map(|&axis| {
                let samples = &oga.samples[axis];
                let series = |f: fn(&oga_engine::drive::DriveSample) -> f64| {
                    samples.iter().map(|d| f(d) as f32).collect()
                };
                AxisFigures {
                    axis,
                    unit: if axis.is_rotary() { "rad" } else { "mm" }.into(),
                    kp: schedule.iter().map(|g| g[axis].kp as f32).collect(),
                    kf: schedule.iter().map(|g| g[axis].kf as f32).collect(),
                    velocity: series(|d| d.velocity),
                    acceleration: series(|d| d.acceleration),
                    jerk: series(|d| d.jerk),
                    current_a: series(|d| d.current),
                    current_change_a: series(|d| d.current_change),
                    limits: problem.limits()[axis].quantity,
                }
            })
            .collect();
        Figures {
            ipo_period_s: ts,
            s_mm: s.iter().map(|&v| v as f32).collect(),
            cutting: machine.trajectory.cutting.clone(),
            eps_c_ref_um: um(&reference.errors.eps_c),
            eps_c_oga_um: um(&oga.errors.eps_c),
            feed_programmed_mm_s: machine
                .trajectory
                .programmed_feed_mm_s
                .iter()
                .map(|&v| v as f32)
                .collect(),
            feed_planned_mm_s: planned,
            axes,
        }
    }
}

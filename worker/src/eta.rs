//! A task's remaining time, as its heartbeats report it (`Heartbeat::remaining_s`; the server's
//! ETA of the prepare and verify phases, docs/design/eta.md).
//!
//! A task is a sequence of [`Stage`]s. Their costs are counted in *passes*: one pass is REF
//! simulated over the whole trajectory with its contour error, timed on this worker when it
//! loaded the prepared job ([`crate::job::Prepared::pass_s`]). A replay on a perturbed model
//! costs one pass by construction (the same simulation with other parameters); the other
//! stages' costs in passes were measured (see the constants). A stage with step progress (a
//! hand-over, a pre-pass) is extrapolated from its own rate once it has one: from its first
//! report of a step done to a later one. The stages
//! done so far correct the rest: their measured time over their predicted time scales what is
//! left (a worker sharing its cores runs every stage slower alike), except the stepped stages,
//! whose cost a pass does not model (a hand-over's seam searches).

use std::time::{Duration, Instant};

/// Passes of the verify task's check of the stitched run (the true run simulated and every
/// rule and limit checked, `engine::search::verify`): 4.96 on `wave --passes 10` and 5.0 on the
/// impeller's first 130 lines, measured on 3de524b.
pub const VERIFY_PASSES: f64 = 5.0;
/// Passes of the dense metrics (the run against the planned path): 0.65 on `wave --passes 10`,
/// 0.2 on the impeller's first 130 lines.
pub const DENSE_PASSES: f64 = 0.5;
/// Passes of one round of held-out replays, one model per thread (the state-space simulator's
/// friction at every RK4 stage), the floors beside them included: nine models on two threads
/// are five rounds, measured 23.5 passes on `wave --passes 10` and 20.8 on the impeller's first
/// 130 lines (4.7 and 4.2 a round).
pub const HELD_OUT_PASSES: f64 = 4.5;
/// Passes of a verify task's end after its last replay: the report and the artefact built and
/// serialised (the schedule of every sample), sent, and checked by the server (which simulates
/// the schedule again and checks it, and draws the plots) before the phase ends. Four runs of
/// the whole impeller through the server on two workers of one thread: 6.2, 6.2, 8.3 and 9.4
/// passes (10, 10, 13.6 and 15.4 s at a pass of about 1.6 s; the server's check shares the two
/// cores with the robustness task when that ends last). bench/served.py prints each run's
/// delivery.
pub const DELIVERY_PASSES: f64 = 8.0;
/// Passes of a whole hand-over, its estimate until it has a rate of its own: a hand-over without
/// seam searches replays the true run and checks each kept gain change (1.7 and 1.5 measured as
/// above). One that searches (inner seams, or `reconcile`) counts its seam-search steps
/// (`engine::search::HandOver::progress`) and has no prior: its rate is that of its searches.
pub const HAND_OVER_PRIOR_PASSES: f64 = 1.6;

/// What a task's computation tells its clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// The current stage has done this many of its steps, of this many.
    Steps(usize, usize),
    /// The current stage ended; the next one starts.
    StageDone,
}

/// One stage of a task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stage {
    /// Its predicted cost in passes; for a stepped stage, the prior until it has a rate of its
    /// own (`None`: no estimate until then).
    passes: Option<f64>,
    /// It reports step progress ([`TaskClock::steps`]).
    stepped: bool,
}

impl Stage {
    /// A stage of `passes` whole-trajectory passes.
    pub fn passes(passes: f64) -> Stage {
        Stage {
            passes: Some(passes.max(0.0)),
            stepped: false,
        }
    }

    /// A stage whose cost is known only once it ends: the task has no estimate until then.
    pub fn unknown() -> Stage {
        Stage {
            passes: None,
            stepped: false,
        }
    }

    /// A stage that reports its steps, extrapolated from its own rate; `prior` passes until it
    /// has one (two reports with steps done).
    pub fn stepped(prior: Option<f64>) -> Stage {
        Stage {
            passes: prior.map(|p| p.max(0.0)),
            stepped: true,
        }
    }
}

/// The stages of one task and how far it got.
#[derive(Clone, Debug)]
pub struct TaskClock {
    /// One pass on this worker, s.
    pass_s: f64,
    stages: Vec<Stage>,
    current: usize,
    stage_started: Instant,
    /// The current stage's steps done and in all (stepped stages).
    steps: (usize, usize),
    /// The first report of the current stage with a step done, and when: its rate is measured
    /// from there. What comes before its first step is not a step (a hand-over's replay up to
    /// its first seam search, a pre-pass's non-cutting approach), and a stage resumed from a
    /// checkpoint starts with an earlier attempt's steps done.
    origin: Option<(usize, Instant)>,
    /// Predicted passes and measured time of the finished unstepped stages.
    finished_passes: f64,
    finished: Duration,
}

impl TaskClock {
    /// A task of `stages` starting at `now`, on a worker where one pass takes `pass_s`.
    pub fn new(pass_s: f64, stages: Vec<Stage>, now: Instant) -> TaskClock {
        TaskClock {
            pass_s: pass_s.max(0.0),
            stages,
            current: 0,
            stage_started: now,
            steps: (0, 0),
            origin: None,
            finished_passes: 0.0,
            finished: Duration::ZERO,
        }
    }

    /// One pass on this worker, s.
    pub fn pass_s(&self) -> f64 {
        self.pass_s
    }

    /// Hears `event` at `now`.
    pub fn on(&mut self, event: Event, now: Instant) {
        match event {
            Event::Steps(done, total) => self.steps(done, total, now),
            Event::StageDone => self.next_stage(now),
        }
    }

    /// The current stage's progress at `now`: `done` of `total` steps.
    pub fn steps(&mut self, done: usize, total: usize, now: Instant) {
        self.steps = (done, total);
        if done > 0 {
            self.origin.get_or_insert((done, now));
        }
    }

    /// What the estimate now rests on: the current stage, and whether that stage's part of it
    /// is its own measured rate (else a prediction). A heartbeat goes out soon after it changes
    /// (`join::heartbeats`), so a phase's ETA does not show a prior for a whole period.
    pub fn basis(&self) -> (usize, bool) {
        (self.current, self.measured())
    }

    /// Whether the current stage is stepped and has a rate of its own.
    fn measured(&self) -> bool {
        let stepped = self.stages.get(self.current).is_some_and(|s| s.stepped);
        stepped && self.origin.is_some_and(|(first, _)| self.steps.0 > first)
    }

    /// The current stage ended at `now`; the next one starts.
    pub fn next_stage(&mut self, now: Instant) {
        // Only a stage whose cost a pass predicts says how fast this worker's passes run.
        if let Some(&Stage {
            passes: Some(passes),
            stepped: false,
        }) = self.stages.get(self.current)
        {
            self.finished_passes += passes;
            self.finished += now.saturating_duration_since(self.stage_started);
        }
        self.current += 1;
        self.stage_started = now;
        self.steps = (0, 0);
        self.origin = None;
    }

    /// Seconds the task still needs at `now`, when every stage left has an estimate.
    pub fn remaining_s(&self, now: Instant) -> Option<f64> {
        // Measured over predicted, from the finished stages that a pass models.
        let scale = if self.finished_passes > 0.0 && self.pass_s > 0.0 {
            self.finished.as_secs_f64() / (self.finished_passes * self.pass_s)
        } else {
            1.0
        };
        let in_stage_s = now
            .saturating_duration_since(self.stage_started)
            .as_secs_f64();
        let predicted = |stage: &Stage| stage.passes.map(|p| scale * p * self.pass_s);
        let current = self.stages.get(self.current)?;
        let (done, total) = self.steps;
        let now_left = if let (true, Some((first, at))) = (self.measured(), self.origin) {
            let since_s = now.saturating_duration_since(at).as_secs_f64();
            since_s * total.saturating_sub(done) as f64 / (done - first) as f64
        } else {
            (predicted(current)? - in_stage_s).max(0.0)
        };
        self.stages[self.current + 1..]
            .iter()
            .try_fold(now_left, |sum, stage| Some(sum + predicted(stage)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t0: Instant, s: f64) -> Instant {
        t0 + Duration::from_secs_f64(s)
    }

    #[test]
    fn a_stage_of_passes_counts_down_from_its_prediction() {
        let t0 = Instant::now();
        let clock = TaskClock::new(2.0, vec![Stage::passes(3.0), Stage::passes(1.0)], t0);
        assert_eq!(clock.remaining_s(t0), Some(8.0));
        assert_eq!(clock.remaining_s(at(t0, 5.0)), Some(3.0));
        // An overrun stage counts as ending now, the rest still to come.
        assert_eq!(clock.remaining_s(at(t0, 7.0)), Some(2.0));
    }

    #[test]
    fn a_stepped_stage_is_extrapolated_from_its_own_rate_once_it_has_made_a_step() {
        let t0 = Instant::now();
        let mut clock =
            TaskClock::new(1.0, vec![Stage::stepped(Some(2.0)), Stage::passes(4.0)], t0);
        assert_eq!(
            clock.remaining_s(t0),
            Some(6.0),
            "the prior before the first step"
        );
        clock.steps(0, 100, t0);
        // The first step ends 6 s in (a hand-over replayed up to its first seam): the rate is
        // measured from there, and until a second step the prior, less the time spent, holds.
        clock.steps(1, 100, at(t0, 6.0));
        assert_eq!(clock.remaining_s(at(t0, 1.0)), Some(5.0));
        assert_eq!(
            clock.remaining_s(at(t0, 6.0)),
            Some(4.0),
            "the prior overrun"
        );
        clock.steps(25, 100, at(t0, 10.0));
        // 24 steps in 4 s: 12.5 s for the 75 left, then the 4 passes.
        assert_eq!(clock.remaining_s(at(t0, 10.0)), Some(16.5));
    }

    #[test]
    fn a_resumed_stage_measures_its_rate_from_its_first_report_not_from_step_zero() {
        let t0 = Instant::now();
        let mut clock = TaskClock::new(1.0, vec![Stage::stepped(Some(2.0))], t0);
        // Resumed at step 900 of 1000: the 900 steps were made by an earlier attempt.
        clock.steps(900, 1000, t0);
        assert_eq!(
            clock.remaining_s(at(t0, 1.0)),
            Some(1.0),
            "the prior, less 1 s"
        );
        clock.steps(950, 1000, at(t0, 5.0));
        assert_eq!(clock.remaining_s(at(t0, 5.0)), Some(5.0));
    }

    #[test]
    fn finished_stages_scale_the_rest_by_their_measured_over_predicted_time() {
        let t0 = Instant::now();
        let mut clock = TaskClock::new(1.0, vec![Stage::passes(2.0), Stage::passes(10.0)], t0);
        // The first stage took twice its prediction: the worker is slower than its pass said.
        clock.next_stage(at(t0, 4.0));
        assert_eq!(clock.remaining_s(at(t0, 4.0)), Some(20.0));
        assert_eq!(clock.remaining_s(at(t0, 9.0)), Some(15.0));
    }

    #[test]
    fn a_stage_of_unknown_cost_does_not_scale_the_stages_after_it() {
        let t0 = Instant::now();
        let stages = vec![Stage::unknown(), Stage::passes(1.0), Stage::passes(3.0)];
        let mut clock = TaskClock::new(1.0, stages, t0);
        assert_eq!(
            clock.remaining_s(t0),
            None,
            "nothing is known of the first stage"
        );
        // The first stage took 30 s, the second its predicted 1 s: the rest is as predicted.
        clock.next_stage(at(t0, 30.0));
        clock.next_stage(at(t0, 31.0));
        assert_eq!(clock.remaining_s(at(t0, 31.0)), Some(3.0));
    }

    #[test]
    fn a_stepped_stages_time_does_not_scale_the_stages_after_it() {
        let t0 = Instant::now();
        let mut clock =
            TaskClock::new(1.0, vec![Stage::stepped(Some(1.0)), Stage::passes(3.0)], t0);
        clock.steps(10, 10, at(t0, 50.0));
        // Seam searches made the hand-over 50 times its prior; replays are not slower for it.
        clock.next_stage(at(t0, 50.0));
        assert_eq!(clock.remaining_s(at(t0, 50.0)), Some(3.0));
    }

    #[test]
    fn the_basis_of_the_estimate_changes_with_each_stage_and_with_a_stages_first_rate() {
        // Each change sends a heartbeat within a second (join::heartbeats).
        let t0 = Instant::now();
        let stages = vec![Stage::passes(1.0), Stage::stepped(None), Stage::passes(1.0)];
        let mut clock = TaskClock::new(1.0, stages, t0);
        assert_eq!(clock.basis(), (0, false));
        clock.next_stage(at(t0, 1.0));
        assert_eq!(clock.basis(), (1, false));
        clock.steps(0, 10, at(t0, 1.0));
        clock.steps(1, 10, at(t0, 3.0));
        assert_eq!(clock.basis(), (1, false), "one step: no rate yet");
        clock.steps(2, 10, at(t0, 4.0));
        assert_eq!(clock.basis(), (1, true), "a rate of its own");
        clock.steps(5, 10, at(t0, 7.0));
        assert_eq!(clock.basis(), (1, true), "the same basis, a newer figure");
        clock.next_stage(at(t0, 9.0));
        assert_eq!(clock.basis(), (2, false));
    }

    #[test]
    fn there_is_no_estimate_while_a_stage_left_has_none_or_after_the_last() {
        let t0 = Instant::now();
        let mut clock = TaskClock::new(1.0, vec![Stage::stepped(None), Stage::passes(1.0)], t0);
        assert_eq!(clock.remaining_s(t0), None, "no step made, no prior");
        clock.steps(1, 4, at(t0, 2.0));
        assert_eq!(
            clock.remaining_s(at(t0, 2.0)),
            None,
            "one step reported: no rate yet"
        );
        clock.steps(2, 4, at(t0, 4.0));
        // One step in the 2 s since the first report: 4 s for the two left, then the pass.
        assert_eq!(clock.remaining_s(at(t0, 4.0)), Some(5.0));
        clock.next_stage(at(t0, 8.0));
        clock.next_stage(at(t0, 9.0));
        assert_eq!(clock.remaining_s(at(t0, 9.0)), None, "every stage done");
    }
}

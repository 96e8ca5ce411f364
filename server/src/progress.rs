//! A job's search progress and its ETA, as pure values (the store reads them, the API shows them).

/// What the segment tasks of one job have done so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SearchProgress {
    /// Steps searched (a finished task counts all its steps).
    pub done: i64,
    /// Steps of every segment task.
    pub total: i64,
    /// When the first segment task was first leased, ms since the epoch.
    pub started_ms: Option<i64>,
    /// Time segment tasks have spent leased, summed over tasks, ms (a task leased again after
    /// an expiry counts from its first lease).
    pub busy_ms: i64,
    /// Steps left in the unfinished segment task with the most left.
    pub longest_left: i64,
    /// Segment tasks leased now.
    pub leased: i64,
}

impl SearchProgress {
    /// Estimated seconds until the search phase ends at `now_ms`, when it can be estimated
    /// (some steps done, some left). The larger of two bounds, both from one task's rate
    /// (`busy_ms / done`, the seconds a task takes a step):
    /// - the steps left, shared by the segment tasks leased now (the workers on the search now).
    ///   When none is leased, the job's rate since its first segment started instead. The job's
    ///   average rate alone counts a worker that was busy elsewhere at the start (with the
    ///   reference task, say) as if it still were: bench/served.py measured it 307 % long in the
    ///   first polls of the whole impeller on two workers;
    /// - the longest unfinished task at one task's rate: a task runs on one worker, so near the
    ///   end, when fewer tasks are left than workers, the job cannot go faster than its longest
    ///   one (bench/eta.py measured the first bound alone 42 % short at 89 % of the steps).
    pub fn eta_s(&self, now_ms: i64) -> Option<f64> {
        let started = self.started_ms?;
        if self.done <= 0 || self.total <= self.done {
            return None;
        }
        let done = self.done as f64;
        let left = (self.total - self.done) as f64;
        let step_s = self.busy_ms.max(0) as f64 / 1000.0 / done;
        let all_workers = if self.leased > 0 {
            step_s * left / self.leased as f64
        } else {
            (now_ms - started).max(0) as f64 / 1000.0 * left / done
        };
        let one_task = step_s * self.longest_left.max(0) as f64;
        Some(all_workers.max(one_task))
    }
}

/// One unfinished task of a phase (not done, failed or cancelled), as the phase's ETA sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnfinishedTask {
    /// Leased now (not queued, blocked or waiting out a backoff).
    pub leased: bool,
    /// The remaining seconds its worker last reported and when, ms since the epoch; `None`
    /// before its first report in the current lease.
    pub reported: Option<(f64, i64)>,
}

/// Estimated seconds until the phase whose unfinished tasks are `tasks` ends at `now_ms`: the
/// longest of their reported remaining times, each less the time since its report (and not
/// below 0). Only when it can be honest: `None` unless there is a task and every one is leased
/// and has reported. A queued task would wait for a worker for a time nobody knows, and a task
/// without a report gives no bound.
pub fn phase_eta_s(tasks: &[UnfinishedTask], now_ms: i64) -> Option<f64> {
    if tasks.is_empty() {
        return None;
    }
    tasks.iter().try_fold(0.0_f64, |longest, t| {
        let (remaining_s, at_ms) = t.reported.filter(|_| t.leased)?;
        let since_s = (now_ms - at_ms).max(0) as f64 / 1000.0;
        Some(longest.max((remaining_s - since_s).max(0.0)))
    })
}

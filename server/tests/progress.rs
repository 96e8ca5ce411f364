//! The search ETA's two bounds, and the prepare and verify phases' ETA.

use oga_server::progress::SearchProgress;

fn progress(done: i64, busy_ms: i64, longest_left: i64) -> SearchProgress {
    SearchProgress {
        done,
        total: 1000,
        started_ms: Some(0),
        busy_ms,
        longest_left,
        leased: 2,
    }
}

#[test]
fn while_many_tasks_are_left_the_eta_is_the_steps_left_at_the_jobs_rate() {
    // Two workers, 10 s in, half the steps done: 10 s more; the longest task alone needs 4 s.
    let eta = progress(500, 20_000, 100).eta_s(10_000).unwrap();
    assert!((eta - 10.0).abs() < 1e-9, "{eta}");
}

#[test]
fn near_the_end_the_eta_is_the_longest_task_at_one_tasks_rate() {
    // Two workers, 18 s in, 900 steps done, 100 left in one task: the job's rate says 2 s, but
    // one worker runs 25 steps/s (900 steps in 36 worker-seconds), so 4 s.
    let eta = progress(900, 36_000, 100).eta_s(18_000).unwrap();
    assert!((eta - 4.0).abs() < 1e-9, "{eta}");
}

#[test]
fn a_worker_busy_elsewhere_at_the_start_does_not_slow_the_estimate_once_it_searches() {
    // 100 s in: one worker searched alone for 50 s (the other ran the reference task), then both.
    // 750 steps in 150 task-seconds: 0.2 s a step; 250 left on two workers is 25 s. The job's
    // average rate since the start (7.5 steps/s) would say 33 s.
    let p = SearchProgress {
        started_ms: Some(0),
        ..progress(750, 150_000, 100)
    };
    let eta = p.eta_s(100_000).unwrap();
    assert!((eta - 25.0).abs() < 1e-9, "{eta}");
    // With no segment leased now (the workers are on other jobs), the job's rate since its start.
    let idle = SearchProgress { leased: 0, ..p };
    let eta = idle.eta_s(100_000).unwrap();
    assert!((eta - 100.0 / 3.0).abs() < 1e-9, "{eta}");
}

#[test]
fn no_eta_before_a_step_is_done_after_the_last_or_before_the_search_started() {
    assert_eq!(progress(0, 0, 1000).eta_s(5_000), None);
    assert_eq!(progress(1000, 40_000, 0).eta_s(20_000), None);
    let not_started = SearchProgress {
        started_ms: None,
        ..progress(10, 1_000, 990)
    };
    assert_eq!(not_started.eta_s(5_000), None);
}

use oga_server::progress::{phase_eta_s, UnfinishedTask};

fn reported(remaining_s: f64, at_ms: i64) -> UnfinishedTask {
    UnfinishedTask {
        leased: true,
        reported: Some((remaining_s, at_ms)),
    }
}

#[test]
fn a_phases_eta_is_its_longest_task_less_the_time_since_each_report() {
    // Reported 30 s at t = 1 s and 20 s at t = 4 s; at t = 6 s: 25 s and 18 s left.
    let eta = phase_eta_s(&[reported(30.0, 1_000), reported(20.0, 4_000)], 6_000).unwrap();
    assert!((eta - 25.0).abs() < 1e-9, "{eta}");
    // A task past its estimate counts as ending now, not as negative time.
    assert_eq!(phase_eta_s(&[reported(2.0, 0)], 10_000), Some(0.0));
}

#[test]
fn a_phase_has_no_eta_while_a_task_waits_for_a_worker_or_has_not_reported() {
    let queued = UnfinishedTask {
        leased: false,
        reported: None,
    };
    let silent = UnfinishedTask {
        leased: true,
        reported: None,
    };
    assert_eq!(phase_eta_s(&[reported(5.0, 0), queued], 0), None);
    assert_eq!(phase_eta_s(&[reported(5.0, 0), silent], 0), None);
    assert_eq!(phase_eta_s(&[], 0), None, "no task: nothing to estimate");
}

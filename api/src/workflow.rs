//! A job's task graph as one pure function: what the completion of a task makes, queues or
//! ends ([`steps`]). The server's store executes the steps in the transaction that files the
//! result; `oga-worker run` walks the same steps in one process. So a served job and an offline
//! run cannot take different paths, and the graph is tested without a database.
//!
//! ```text
//! calibrate ×(1+starts) ─(the last)─▶ prepare ─▶ prepass ×searches ─(the last)─▶ join ─▶ segments ×n + reference ─(all done)─▶ verify (+ robustness) ─▶ finished
//! (K* given: no calibrate) ──────────▶ prepare └──────────(no pre-pass)──────────────────▶ segments ×n + reference ─ …
//! ```
//!
//! [`submitted`] gives the first tasks: one `calibrate` task per descent of the calibration
//! when the job calibrates `K*`, else the `prepare` task.
//! (ARCHITECTURE.md, "State machines", gives the states of one task.)

use oga_engine::search::Member;

/// A task that completed, with what the store knows of its job at that moment.
#[derive(Clone, Debug, PartialEq)]
pub enum Completed {
    /// A descent of the calibration; `pending`: the job's descents not done yet, this one
    /// excluded.
    Calibrate { pending: usize },
    /// The prepare task; `prepasses`: the searches whose pre-pass is still to run (none when the
    /// prepared job carries its restart point, e.g. without `restart: prepass`).
    Prepare { prepasses: Vec<Option<Member>> },
    /// A pre-pass; `pending`: the job's pre-passes not done yet, this one excluded.
    Prepass { pending: usize },
    /// A segment, or the reference on the perturbed models.
    SearchPart,
    /// The robustness task; `verified`: the verify task is done.
    Robustness { verified: bool },
    /// The verify task; `waits`: the job has a robustness task that is not done yet.
    Verify { waits: bool },
}

/// What the store (or `oga-worker run`) does next, in order.
#[derive(Clone, Debug, PartialEq)]
pub enum Step {
    /// Make one `calibrate` task per descent, starts `0 .. n` (0: from the starting gains;
    /// the others: the check's seeded starts).
    MakeCalibrations(usize),
    /// Make the `prepare` task; after calibrate tasks, it joins their descents into `K*`.
    MakePrepare,
    /// Make one pre-pass task per search, in this order (the order their outcomes are joined
    /// in), and the reference task beside them; the job is prepared.
    MakePrepasses(Vec<Option<Member>>),
    /// Join the job's pre-passes into its restart point.
    JoinPrepasses,
    /// Make the segment tasks, the reference task unless it exists, the blocked verify task
    /// and, when the plan has one, the blocked robustness task; the job enters its search.
    StartSearch,
    /// Queue the verify (and robustness) task, if every segment and the reference are done.
    UnblockVerify,
    /// Store the verification (joined with the robustness share) as the job's result: done.
    FinishJob,
}

/// The steps of a job just submitted: `descents` calibrate tasks when it calibrates `K*`
/// ([`crate::spec::JobSpec::calibration_descents`]), else (0) the prepare task alone.
pub fn submitted(descents: usize) -> Vec<Step> {
    match descents {
        0 => vec![Step::MakePrepare],
        n => vec![Step::MakeCalibrations(n)],
    }
}

/// The steps after `completed`. A job that is no longer `live` (failed or cancelled while this
/// task was leased) gets no new tasks and no result from it.
pub fn steps(completed: Completed, live: bool) -> Vec<Step> {
    match completed {
        // Unblocking only queues blocked tasks, which a failed or cancelled job has none of.
        Completed::SearchPart => vec![Step::UnblockVerify],
        _ if !live => Vec::new(),
        Completed::Calibrate { pending: 0 } => vec![Step::MakePrepare],
        Completed::Calibrate { .. } => Vec::new(),
        Completed::Prepare { prepasses } if prepasses.is_empty() => {
            vec![Step::StartSearch, Step::UnblockVerify]
        }
        Completed::Prepare { prepasses } => vec![Step::MakePrepasses(prepasses)],
        Completed::Prepass { pending: 0 } => {
            vec![Step::JoinPrepasses, Step::StartSearch, Step::UnblockVerify]
        }
        Completed::Prepass { .. } => Vec::new(),
        Completed::Robustness { verified: true } | Completed::Verify { waits: false } => {
            vec![Step::FinishJob]
        }
        Completed::Robustness { verified: false } | Completed::Verify { waits: true } => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use oga_engine::search::Member;

    #[test]
    fn a_job_that_calibrates_starts_with_its_descents_and_the_last_makes_the_prepare_task() {
        assert_eq!(submitted(3), [Step::MakeCalibrations(3)]);
        assert!(steps(Completed::Calibrate { pending: 2 }, true).is_empty());
        assert!(steps(Completed::Calibrate { pending: 1 }, true).is_empty());
        assert_eq!(
            steps(Completed::Calibrate { pending: 0 }, true),
            [Step::MakePrepare]
        );
    }

    #[test]
    fn a_job_with_its_reference_gains_given_starts_with_the_prepare_task() {
        assert_eq!(submitted(0), [Step::MakePrepare]);
    }

    #[test]
    fn a_job_without_a_pre_pass_starts_its_search_when_prepared() {
        let after = steps(Completed::Prepare { prepasses: vec![] }, true);
        assert_eq!(after, [Step::StartSearch, Step::UnblockVerify]);
    }

    #[test]
    fn the_last_pre_pass_joins_them_and_starts_the_search() {
        let members = vec![Some(Member::Kf), Some(Member::Kp)];
        assert_eq!(
            steps(
                Completed::Prepare {
                    prepasses: members.clone()
                },
                true
            ),
            [Step::MakePrepasses(members)]
        );
        assert!(steps(Completed::Prepass { pending: 1 }, true).is_empty());
        assert_eq!(
            steps(Completed::Prepass { pending: 0 }, true),
            [Step::JoinPrepasses, Step::StartSearch, Step::UnblockVerify]
        );
    }

    #[test]
    fn the_later_of_verify_and_robustness_finishes_the_job() {
        assert!(steps(Completed::Verify { waits: true }, true).is_empty());
        assert_eq!(
            steps(Completed::Robustness { verified: true }, true),
            [Step::FinishJob]
        );
        assert!(steps(Completed::Robustness { verified: false }, true).is_empty());
        assert_eq!(
            steps(Completed::Verify { waits: false }, true),
            [Step::FinishJob]
        );
    }

    #[test]
    fn a_job_that_failed_or_was_cancelled_gets_no_new_tasks_and_no_result() {
        for done in [
            Completed::Calibrate { pending: 0 },
            Completed::Prepare { prepasses: vec![] },
            Completed::Prepare {
                prepasses: vec![None],
            },
            Completed::Prepass { pending: 0 },
            Completed::Robustness { verified: true },
            Completed::Verify { waits: false },
        ] {
            assert!(steps(done.clone(), false).is_empty(), "{done:?}");
        }
        assert_eq!(steps(Completed::SearchPart, false), [Step::UnblockVerify]);
    }
}

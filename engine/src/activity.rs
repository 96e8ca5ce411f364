//! How much a schedule's gains move: per tuned axis and gain, the reversals of direction (per
//! second) and the total variation against the range. A gain that reverses tens of times a
//! second inside the servo bandwidth is fitted to the model's detail (the robust-schedules
//! issue); the report gives these figures beside the held-out ones (docs/model.md §15).

use crate::axis::{Axis, Gains, PerAxis};
use serde::{Deserialize, Serialize};

/// The movement of one gain over a schedule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Activity {
    /// Changes of direction: a rise followed (after any holds) by a fall, or a fall by a rise.
    pub reversals: usize,
    /// `reversals` over the schedule's duration, 1/s.
    pub reversals_per_s: f64,
    /// `Σ |g(k+1) − g(k)|`, in the gain's unit.
    pub total_variation: f64,
    /// `max g − min g`, in the gain's unit.
    pub range: f64,
}

/// The movement of `KP` and `KF` of one axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct GainActivity {
    pub kp: Activity,
    pub kf: Activity,
}

/// The activity of `values`, one per IPO sample of period `ts` (s).
pub fn activity(values: impl IntoIterator<Item = f64>, ts: f64) -> Activity {
    let mut a = Activity::default();
    let (mut prev, mut lo, mut hi) = (None::<f64>, f64::INFINITY, f64::NEG_INFINITY);
    let mut direction = 0.0_f64;
    let mut n = 0usize;
    for v in values {
        n += 1;
        lo = lo.min(v);
        hi = hi.max(v);
        if let Some(p) = prev {
            let d = v - p;
            a.total_variation += d.abs();
            if d != 0.0 {
                if direction != 0.0 && d.signum() != direction {
                    a.reversals += 1;
                }
                direction = d.signum();
            }
        }
        prev = Some(v);
    }
    let duration = n.saturating_sub(1) as f64 * ts;
    a.reversals_per_s = if duration > 0.0 {
        a.reversals as f64 / duration
    } else {
        0.0
    };
    a.range = if n > 0 { hi - lo } else { 0.0 };
    a
}

/// The activity of both gains of each of `axes` over `schedule` (one entry per IPO sample of
/// period `ts`, s).
pub fn schedule_activity(
    schedule: &[PerAxis<Gains>],
    axes: &[Axis],
    ts: f64,
) -> Vec<(Axis, GainActivity)> {
    axes.iter()
        .map(|&axis| {
            let gain = |f: fn(&Gains) -> f64| activity(schedule.iter().map(|g| f(&g[axis])), ts);
            (
                axis,
                GainActivity {
                    kp: gain(|g| g.kp),
                    kf: gain(|g| g.kf),
                },
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_gain_has_no_activity_and_a_zig_zag_reverses_at_every_turn() {
        let held = activity([1.0; 11], 0.006);
        assert_eq!(held, Activity::default());
        // Up, hold, up, down, down, hold, up: two reversals over 7 intervals of 0.5 s.
        let a = activity([0.0, 1.0, 1.0, 2.0, 1.5, 1.0, 1.0, 1.25], 0.5);
        assert_eq!(a.reversals, 2);
        assert_eq!(a.reversals_per_s, 2.0 / 3.5);
        assert_eq!(a.total_variation, 1.0 + 1.0 + 0.5 + 0.5 + 0.25);
        assert_eq!(a.range, 2.0);
    }
}

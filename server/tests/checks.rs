//! What the store checks of a segment result's safeguard (docs/model.md §12): finite measures
//! and a decision that follows from them. (That it is present exactly on a whole piece with a
//! cutting sample is checked against the job's trajectory: `tests/tests/trust.rs`.)

use oga_engine::axis::PerAxis;
use oga_engine::drive::DriveParams;
use oga_engine::profile::MachineProfile;
use oga_engine::search::{Boundary, Safeguard, SearchState, SegmentResult, SegmentSpec};
use oga_server::checks::check_segment;

fn segment(boundary: Boundary) -> SegmentSpec {
    SegmentSpec {
        index: 1,
        start: 100,
        end: 160,
        warmup: 0,
        boundary,
        member: None,
        anchor: 0,
    }
}

fn result(own: SegmentSpec, safeguard: Safeguard) -> SegmentResult {
    let profile = MachineProfile::mikron_ucp710();
    SegmentResult {
        segment: own,
        offsets: vec![PerAxis::default(); own.end - own.start],
        tally: Default::default(),
        start_state: SearchState {
            k: own.start,
            drives: PerAxis::from_fn(|a| DriveParams::new(&profile, a).at_rest(0.0)),
            offsets: PerAxis::default(),
        },
        error_um: None,
        safeguard: Some(safeguard),
    }
}

fn refused_field(own: SegmentSpec, safeguard: Safeguard) -> Option<String> {
    check_segment(&own, &result(own, safeguard))
        .err()
        .map(|e| e.field)
}

const LOST: Safeguard = Safeguard {
    searched_um: 0.4,
    holding_reference_um: 0.1,
    fell_back: true,
};

#[test]
fn a_safeguard_that_follows_from_its_measures_is_accepted_on_a_whole_piece() {
    for boundary in [Boundary::Start, Boundary::Independent, Boundary::Anchored] {
        assert_eq!(refused_field(segment(boundary), LOST), None);
        let won = Safeguard {
            fell_back: false,
            ..LOST
        };
        assert_eq!(
            refused_field(
                segment(boundary),
                Safeguard {
                    searched_um: 0.05,
                    ..won
                }
            ),
            None
        );
    }
}

#[test]
fn a_safeguard_that_contradicts_its_measures_is_refused_naming_its_decision() {
    let own = segment(Boundary::Independent);
    let kept_search_that_lost = Safeguard {
        fell_back: false,
        ..LOST
    };
    assert_eq!(
        refused_field(own, kept_search_that_lost).as_deref(),
        Some("result.safeguard.fell_back")
    );
    let tie_given_to_k_star = Safeguard {
        searched_um: 0.1,
        ..LOST
    };
    assert_eq!(
        refused_field(own, tie_given_to_k_star).as_deref(),
        Some("result.safeguard.fell_back"),
        "on a tie the search is kept"
    );
}

#[test]
fn a_safeguard_with_a_measure_not_finite_or_negative_is_refused_naming_the_measure() {
    let own = segment(Boundary::Independent);
    for (bad, field) in [
        (
            Safeguard {
                searched_um: f64::NAN,
                ..LOST
            },
            "result.safeguard.searched_um",
        ),
        (
            Safeguard {
                holding_reference_um: -0.1,
                ..LOST
            },
            "result.safeguard.holding_reference_um",
        ),
    ] {
        assert_eq!(refused_field(own, bad).as_deref(), Some(field), "{bad:?}");
    }
}

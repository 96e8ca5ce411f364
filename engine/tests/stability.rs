//! Stability margins of the position loop (docs/model.md §4).

use oga_engine::axis::Axis;
use oga_engine::profile::MachineProfile;
use oga_engine::stability::{analyse, check_ranges, PositionLoop};

#[test]
fn default_profile_has_the_design_stable_kp_bounds() {
    let s = analyse(&MachineProfile::mikron_ucp710());
    for (axis, expected) in [
        (Axis::Y, 3.44),
        (Axis::Z, 2.75),
        (Axis::A, 2.74),
        (Axis::X, 3.43),
        (Axis::C, 3.28),
    ] {
        let got = s[axis].kp_max;
        assert!(
            (got - expected).abs() <= 0.03,
            "axis {axis}: kp_max {got}, expected {expected} ± 0.03"
        );
    }
}

#[test]
fn gain_margin_binds_at_the_bound_and_falls_with_kp() {
    let profile = MachineProfile::mikron_ucp710();
    let lp = PositionLoop::new(&profile, Axis::Y);
    let bound = lp.max_admissible_kp();
    let at = lp.margins(bound);
    assert!(
        (at.gain_margin_db - 15.0).abs() < 1e-3,
        "GM at bound {}",
        at.gain_margin_db
    );
    assert!(at.phase_margin_deg > 70.0);
    // GM(KP) = GM(1) − 20·log10(KP): the phase does not depend on KP.
    let (g1, g2) = (
        lp.margins(1.0).gain_margin_db,
        lp.margins(2.0).gain_margin_db,
    );
    assert!((g1 - g2 - 20.0 * 2f64.log10()).abs() < 1e-6);
}

#[test]
fn a_kp_range_beyond_the_bound_is_refused_naming_the_axis() {
    let mut profile = MachineProfile::mikron_ucp710();
    assert!(check_ranges(&profile, &Axis::ALL).is_ok());
    profile.axes.z.kp_range = [0.9, 3.0];
    let err = check_ranges(&profile, &[Axis::Y, Axis::Z]).unwrap_err();
    assert_eq!(err.field, "axes.z.kp_range");
    assert!(err.message.contains("axis Z"), "{err}");
}

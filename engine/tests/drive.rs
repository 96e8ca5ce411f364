//! Feed-drive simulator against closed-form results.

use oga_engine::axis::Axis;
use oga_engine::axis::Gains;
use oga_engine::drive::{DriveParams, DriveSample};
use oga_engine::kv_from_kp;
use oga_engine::profile::MachineProfile;

/// The default profile with friction, gravity and the current clamp switched off.
fn linear_profile() -> MachineProfile {
    let mut p = MachineProfile::mikron_ucp710();
    for axis in Axis::ALL {
        let a = &mut p.axes[axis];
        a.coulomb_nm = 0.0;
        a.viscous_nms_per_rad = 0.0;
        a.load_torque_nm = 0.0;
        a.max_current_a = 1e9;
    }
    p
}

/// Runs a ramp at `v` mm/s for `seconds` and returns the following error at every IPO sample.
fn ramp_errors(params: &DriveParams, gains: Gains, v: f64, seconds: f64) -> Vec<f64> {
    let ts = params.ipo_period();
    let n = (seconds / ts) as usize;
    let setpoints: Vec<f64> = (1..=n).map(|k| v * ts * k as f64).collect();
    let mut state = params.at_rest(0.0);
    let mut out = vec![DriveSample::default(); n];
    params.run(&mut state, &setpoints, |_| gains, &mut out);
    setpoints
        .iter()
        .zip(&out)
        .map(|(q, s)| q - s.position)
        .collect()
}

#[test]
fn steady_following_error_on_a_ramp_is_one_minus_kf_times_v_over_kv() {
    let profile = linear_profile();
    let params = DriveParams::new(&profile, Axis::Y);
    let v = 40.0;
    for gains in [
        Gains { kp: 1.2, kf: 0.0 },
        Gains { kp: 2.0, kf: 0.5 },
        Gains { kp: 3.0, kf: 0.8 },
    ] {
        let errors = ramp_errors(&params, gains, v, 2.0);
        let steady = *errors.last().unwrap();
        let expected = (1.0 - gains.kf) * v / kv_from_kp(gains.kp);
        let rel = (steady - expected).abs() / expected;
        assert!(
            rel < 0.01,
            "gains {gains:?}: steady error {steady} mm, expected {expected} mm ({:.3} %)",
            rel * 100.0
        );
    }
}

#[test]
fn halving_the_integration_step_changes_the_tracking_error_by_less_than_one_percent() {
    // With friction on (the non-linear case), on an accelerating ramp.
    let profile = MachineProfile::mikron_ucp710();
    for axis in [Axis::Y, Axis::Z, Axis::A] {
        let coarse = DriveParams::new(&profile, axis);
        let fine = coarse.with_mech_substeps(2);
        let ts = coarse.ipo_period();
        let scale = if axis.is_rotary() { 0.02 } else { 1.0 };
        let setpoints: Vec<f64> = (1..=300)
            .map(|k| {
                let t = k as f64 * ts;
                scale * (20.0 * t * t + 5.0 * (3.0 * t).sin())
            })
            .collect();
        let gains = Gains { kp: 1.5, kf: 0.7 };
        let run = |p: &DriveParams| {
            let mut s = p.at_rest(0.0);
            let mut out = vec![DriveSample::default(); setpoints.len()];
            p.run(&mut s, &setpoints, |_| gains, &mut out);
            out
        };
        let (a, b) = (run(&coarse), run(&fine));
        let max_error = setpoints
            .iter()
            .zip(&a)
            .map(|(q, s)| (q - s.position).abs())
            .fold(0.0, f64::max);
        let max_change = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x.position - y.position).abs())
            .fold(0.0, f64::max);
        assert!(
            max_change < 0.01 * max_error,
            "axis {axis}: step halving moved the position by {max_change}, tracking error {max_error}"
        );
    }
}

#[test]
fn a_drive_at_rest_stays_at_rest_holding_its_load() {
    let profile = MachineProfile::mikron_ucp710();
    let params = DriveParams::new(&profile, Axis::Z);
    let mut state = params.at_rest(12.5);
    for _ in 0..500 {
        let s = params.step(&mut state, 12.5, Gains { kp: 1.8, kf: 0.8 });
        assert!(
            (s.position - 12.5).abs() < 1e-9,
            "drifted to {}",
            s.position
        );
    }
    let hold = profile.axes.z.load_torque_nm / profile.axes.z.torque_constant_nm_per_a;
    assert!((state.current - hold).abs() < 1e-9);
}

#[test]
fn resuming_from_a_captured_state_gives_bit_identical_samples() {
    let profile = MachineProfile::mikron_ucp710();
    let params = DriveParams::new(&profile, Axis::A);
    let setpoints: Vec<f64> = (1..=400)
        .map(|k| 0.3 * (k as f64 * 0.006 * 2.0).sin())
        .collect();
    let gains = |k: usize| Gains {
        kp: 1.0 + 0.001 * (k % 7) as f64,
        kf: 0.9 - 0.001 * (k % 5) as f64,
    };
    let mut straight = params.at_rest(0.0);
    let mut all = vec![DriveSample::default(); setpoints.len()];
    params.run(&mut straight, &setpoints, gains, &mut all);

    let split = 173;
    let mut first = params.at_rest(0.0);
    let mut head = vec![DriveSample::default(); split];
    params.run(&mut first, &setpoints[..split], gains, &mut head);
    // Capture through JSON, as a checkpoint would.
    let text = serde_json::to_string(&first).unwrap();
    let mut resumed: oga_engine::drive::DriveState = serde_json::from_str(&text).unwrap();
    assert_eq!(resumed, first);
    let mut tail = vec![DriveSample::default(); setpoints.len() - split];
    params.run(
        &mut resumed,
        &setpoints[split..],
        |i| gains(i + split),
        &mut tail,
    );
    head.extend(tail);
    for (k, (a, b)) in all.iter().zip(&head).enumerate() {
        assert_eq!(a.position.to_bits(), b.position.to_bits(), "sample {k}");
        assert_eq!(a.current.to_bits(), b.current.to_bits(), "sample {k}");
    }
}

#[test]
fn the_current_clamp_limits_the_motor_current() {
    let profile = MachineProfile::mikron_ucp710();
    let params = DriveParams::new(&profile, Axis::Y);
    let mut state = params.at_rest(0.0);
    // A 5 mm step demands far more than the clamp allows.
    let mut peak: f64 = 0.0;
    for _ in 0..50 {
        peak = peak.max(
            params
                .step(&mut state, 5.0, Gains { kp: 3.0, kf: 0.0 })
                .current
                .abs(),
        );
    }
    let i_max = profile.axes.y.max_current_a;
    assert!(
        peak <= i_max + 1e-9 && peak > 0.9 * i_max,
        "peak current {peak} A"
    );
}

#[test]
fn a_setpoint_lead_puts_a_ramp_ahead_by_its_time_and_none_changes_nothing() {
    let profile = linear_profile();
    let nominal = DriveParams::new(&profile, Axis::Y);
    let gains = Gains { kp: 2.0, kf: 0.5 };
    let v = 40.0;
    let base = ramp_errors(&nominal, gains, v, 2.0);
    let unshifted = ramp_errors(&nominal.with_setpoint_lead(0.0), gains, v, 2.0);
    assert!(
        base.iter()
            .zip(&unshifted)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "a lead of 0 must give the nominal drive bit for bit"
    );
    for lead_cycles in [1.0, -0.5] {
        let errors = ramp_errors(&nominal.with_setpoint_lead(lead_cycles), gains, v, 2.0);
        let ahead = base.last().unwrap() - errors.last().unwrap();
        let expected = v * lead_cycles * profile.velocity_period_s;
        assert!(
            (ahead - expected).abs() < 0.01 * expected.abs(),
            "lead {lead_cycles} Tv: the axis is {ahead} mm ahead on the ramp, expected {expected} mm"
        );
    }
}

use super::*;
use crate::axis::Gains;
use proptest::prelude::*;
use std::f64::consts::PI;

/// Back-and-forth `(1 − cos)` moves of amplitude `amplitude` at rising frequencies, with rests
/// between them: reversals, accelerations and several speeds.
fn excitation(amplitude: f64, ts: f64) -> Vec<f64> {
    let mut x = vec![0.0; 40];
    for f in [0.25, 0.5, 1.0, 2.0, 3.0] {
        let n = (2.0 / f / ts).round() as usize;
        x.extend((0..n).map(|k| 0.5 * amplitude * (1.0 - (2.0 * PI * f * k as f64 * ts).cos())));
        x.extend(std::iter::repeat_n(0.0, 40));
    }
    x
}

fn truth(base: &MachineProfile) -> MachineProfile {
    let mut t = base.clone();
    let y = &mut t.axes.y;
    y.inertia_kg_m2 *= 1.15;
    y.viscous_nms_per_rad *= 2.0;
    y.coulomb_nm *= 0.7;
    y.load_torque_nm = 0.4;
    t
}

fn record(profile: &MachineProfile, axis: Axis, setpoints: Vec<f64>, current: bool) -> AxisRecord {
    let gains = vec![Gains { kp: 1.2, kf: 0.9 }; setpoints.len()];
    let mut r = AxisRecord {
        positions: vec![0.0; setpoints.len()],
        currents: None,
        setpoints,
        gains,
    };
    let sim = replay(profile, axis, &r);
    r.positions = sim.iter().map(|s| s.position).collect();
    if current {
        r.currents = Some(sim.iter().map(|s| s.current).collect());
    }
    r
}

/// SplitMix64 and Box–Muller: seeded, reproducible sensor noise.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        crate::robustness::uniform(&mut self.0)
    }

    fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        (-2.0 * u.ln()).sqrt() * (2.0 * PI * self.uniform()).cos()
    }
}

fn estimate(fit: &AxisFit, p: Parameter) -> Estimate {
    *fit.estimates.iter().find(|e| e.parameter == p).unwrap()
}

#[test]
fn noise_free_trace_recovers_every_mechanical_parameter() {
    let base = MachineProfile::mikron_ucp710();
    let truth = truth(&base);
    let r = record(&truth, Axis::Y, excitation(10.0, base.ipo_period_s), true);
    let fit = identify(&base, Axis::Y, &r, IdentifyOptions::default()).unwrap();
    for p in Parameter::MECHANICS {
        let e = estimate(&fit, p);
        let t = p.get(&truth, Axis::Y);
        assert!(
            (e.value - t).abs() <= 0.05 * t.abs().max(1e-3),
            "{}: fitted {} vs true {t} ({:?})",
            p.field(),
            e.value,
            fit.warnings
        );
    }
    assert!(fit.residuals.rms_position < 1e-4 * fit.residuals.rms_tracking_error);
    assert!(fit.warnings.is_empty(), "{:?}", fit.warnings);
}

#[test]
fn every_parameter_lies_in_its_interval_with_20_bit_encoder_and_current_noise() {
    let base = MachineProfile::mikron_ucp710();
    let truth = truth(&base);
    let mut r = record(&truth, Axis::Y, excitation(10.0, base.ipo_period_s), true);
    // A 20-bit encoder on the motor: lead / 2^20 per count.
    let count = 10.0 / f64::from(1u32 << 20);
    let mut noise = Noise(7);
    for x in &mut r.positions {
        *x = (*x / count).round() * count;
    }
    for i in r.currents.as_mut().unwrap() {
        *i += 0.05 * noise.normal();
    }
    let fit = identify(&base, Axis::Y, &r, IdentifyOptions::default()).unwrap();
    for e in &fit.estimates {
        let t = e.parameter.get(&truth, Axis::Y);
        let [lo, hi] = e
            .ci95
            .unwrap_or_else(|| panic!("{:?} has no interval", e.parameter));
        assert!(
            lo <= t && t <= hi,
            "{}: true {t} outside [{lo}, {hi}]",
            e.parameter.field()
        );
    }
    let j = estimate(&fit, Parameter::InertiaKgM2);
    assert!((j.value / truth.axes.y.inertia_kg_m2 - 1.0).abs() < 0.05);
}

#[test]
fn velocity_loop_is_fitted_when_asked() {
    let base = MachineProfile::mikron_ucp710();
    let mut truth = truth(&base);
    truth.axes.y.velocity_kp_nms_per_rad *= 0.8;
    truth.axes.y.velocity_tn_s *= 1.3;
    let r = record(&truth, Axis::Y, excitation(10.0, base.ipo_period_s), true);
    let options = IdentifyOptions {
        velocity_loop: true,
        smoothing: false,
    };
    let fit = identify(&base, Axis::Y, &r, options).unwrap();
    for p in [
        Parameter::VelocityKpNmsPerRad,
        Parameter::VelocityTnS,
        Parameter::InertiaKgM2,
    ] {
        let (e, t) = (estimate(&fit, p).value, p.get(&truth, Axis::Y));
        assert!((e / t - 1.0).abs() < 0.05, "{}: {e} vs {t}", p.field());
    }
}

#[test]
fn a_trace_without_current_is_fitted_to_position_and_says_so() {
    let base = MachineProfile::mikron_ucp710();
    let truth = truth(&base);
    let r = record(&truth, Axis::Y, excitation(10.0, base.ipo_period_s), false);
    let fit = identify(&base, Axis::Y, &r, IdentifyOptions::default()).unwrap();
    assert_eq!(fit.start, "base profile");
    assert!(fit.warnings.iter().any(|w| w.contains("no current column")));
    assert!(fit.residuals.rms_current_a.is_none());
    let j = estimate(&fit, Parameter::InertiaKgM2);
    assert!((j.value / truth.axes.y.inertia_kg_m2 - 1.0).abs() < 0.05);
}

#[test]
fn a_one_way_move_warns_that_only_standstills_separate_friction_from_load() {
    let base = MachineProfile::mikron_ucp710();
    let ts = base.ipo_period_s;
    let n = 400;
    let mut x = vec![0.0; 20];
    x.extend((0..n).map(|k| 20.0 * (0.5 - 0.5 * (PI * k as f64 / n as f64).cos())));
    x.extend(std::iter::repeat_n(20.0, 40));
    let r = record(&base, Axis::Y, x, true);
    assert_eq!(r.reversals(), 0);
    let fit = identify(&base, Axis::Y, &r, IdentifyOptions::default()).unwrap();
    assert!(
        fit.warnings.iter().any(|w| w.contains("never reverses")),
        "{:?} at ts {ts}",
        fit.warnings
    );
}

#[test]
fn records_that_cannot_be_fitted_are_refused_with_the_reason() {
    let base = MachineProfile::mikron_ucp710();
    let good = record(&base, Axis::Y, excitation(10.0, base.ipo_period_s), true);
    let mut short = good.clone();
    for v in [
        &mut short.setpoints,
        &mut short.positions,
        short.currents.as_mut().unwrap(),
    ] {
        v.truncate(50);
    }
    short.gains.truncate(50);
    assert_eq!(
        identify(&base, Axis::Y, &short, IdentifyOptions::default()),
        Err(IdentifyError::TooShort(50))
    );
    let mut moving = good.clone();
    moving.setpoints[0] = -1.0;
    assert!(matches!(
        identify(&base, Axis::Y, &moving, IdentifyOptions::default()),
        Err(IdentifyError::NotAtRest(_))
    ));
    let mut nan = good.clone();
    nan.positions[77] = f64::NAN;
    assert_eq!(
        identify(&base, Axis::Y, &nan, IdentifyOptions::default()),
        Err(IdentifyError::NotFinite(77, "position"))
    );
    let mut still = good;
    still.setpoints.iter_mut().for_each(|x| *x = 3.0);
    assert!(matches!(
        identify(&base, Axis::Y, &still, IdentifyOptions::default()),
        Err(IdentifyError::NoMotion(_))
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(8))]
    #[test]
    fn random_admissible_profiles_round_trip(
        inertia in 0.003f64..0.03,
        viscous in 0.0f64..0.02,
        coulomb in 0.2f64..2.0,
        load in -6.0f64..6.0,
    ) {
        let base = MachineProfile::mikron_ucp710();
        let mut truth = base.clone();
        let z = &mut truth.axes.z;
        z.inertia_kg_m2 = inertia;
        z.viscous_nms_per_rad = viscous;
        z.coulomb_nm = coulomb;
        z.load_torque_nm = load;
        truth.validate().unwrap();
        let r = record(&truth, Axis::Z, excitation(8.0, base.ipo_period_s), true);
        let fit = identify(&base, Axis::Z, &r, IdentifyOptions::default()).unwrap();
        let j = estimate(&fit, Parameter::InertiaKgM2).value;
        let tc = estimate(&fit, Parameter::CoulombNm).value;
        prop_assert!((j / inertia - 1.0).abs() < 0.05, "J {} vs {}", j, inertia);
        prop_assert!((tc / coulomb - 1.0).abs() < 0.05, "Tc {} vs {}", tc, coulomb);
    }
}

/// The current sampled at the end of each IPO period carries the velocity loop's ripple, whose
/// phase turns with `J`: along `J` the current's cost has narrow minima side by side. Two
/// proptest cases that failed CI, where a fit weighting the current from the start stopped at
/// `J` 0.0027 for 0.0037 and 0.0030 for 0.0034.
#[test]
fn inertia_is_found_where_the_sampled_current_has_a_neighbouring_minimum() {
    let base = MachineProfile::mikron_ucp710();
    for inertia in [0.003746623093036914, 0.003395704702596216] {
        let mut truth = base.clone();
        let z = &mut truth.axes.z;
        z.inertia_kg_m2 = inertia;
        z.viscous_nms_per_rad = 0.0;
        z.coulomb_nm = 0.2;
        z.load_torque_nm = 0.0;
        let r = record(&truth, Axis::Z, excitation(8.0, base.ipo_period_s), true);
        let fit = identify(&base, Axis::Z, &r, IdentifyOptions::default()).unwrap();
        let j = estimate(&fit, Parameter::InertiaKgM2).value;
        assert!((j / inertia - 1.0).abs() < 1e-3, "J {j} vs {inertia}");
        assert!(fit.residuals.rms_position < 1e-4 * fit.residuals.rms_tracking_error);
    }
}

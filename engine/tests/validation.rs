//! Machine profile validation: each bad field gives its own error.

use oga_engine::profile::{MachineProfile, Transmission};

#[test]
fn the_builtin_profile_is_valid_and_round_trips_through_json_and_toml() {
    let p = MachineProfile::mikron_ucp710();
    p.validate().unwrap();
    let json = serde_json::to_string(&p).unwrap();
    assert_eq!(MachineProfile::from_json_str(&json).unwrap(), p);
    let toml = toml::to_string(&p).unwrap();
    assert_eq!(MachineProfile::from_toml_str(&toml).unwrap(), p);
}

#[test]
fn each_bad_profile_field_is_named() {
    type Mutation = fn(&mut MachineProfile);
    let cases: Vec<(&str, Mutation)> = vec![
        ("axes.y.inertia_kg_m2", |p| p.axes.y.inertia_kg_m2 = 0.0),
        ("axes.z.inertia_kg_m2", |p| {
            p.axes.z.inertia_kg_m2 = f64::NAN
        }),
        ("axes.x.viscous_nms_per_rad", |p| {
            p.axes.x.viscous_nms_per_rad = -1.0
        }),
        ("axes.a.coulomb_nm", |p| p.axes.a.coulomb_nm = f64::INFINITY),
        ("axes.c.max_current_a", |p| p.axes.c.max_current_a = 1.0),
        ("axes.z.load_torque_nm", |p| {
            p.axes.z.load_torque_nm = 1000.0
        }),
        ("axes.y.kp_range", |p| p.axes.y.kp_range = [2.0, 1.0]),
        ("axes.y.kf_range", |p| p.axes.y.kf_range = [-0.1, 1.0]),
        ("axes.a.transmission", |p| {
            p.axes.a.transmission = Transmission::LeadMm(10.0)
        }),
        ("axes.x.transmission", |p| {
            p.axes.x.transmission = Transmission::LeadMm(0.0)
        }),
        ("axes.y.v_max", |p| p.axes.y.v_max = 0.0),
        ("axes.z.j_max", |p| p.axes.z.j_max = -5.0),
        ("axes.y.default_gains.kp", |p| {
            p.axes.y.default_gains.kp = 9.0
        }),
        ("position_period_s", |p| p.position_period_s = 0.0025),
        ("current_lag_s", |p| p.current_lag_s = 0.0),
        ("current_delay_cycles", |p| p.current_delay_cycles = 7.0),
        ("name", |p| p.name = " ".into()),
    ];
    for (field, mutate) in cases {
        let mut p = MachineProfile::mikron_ucp710();
        mutate(&mut p);
        let err = p.validate().expect_err(field);
        assert_eq!(err.field, field, "{err}");
        assert!(!err.message.is_empty());
    }
}

#[test]
fn unknown_profile_fields_are_rejected() {
    let mut v = serde_json::to_value(MachineProfile::mikron_ucp710()).unwrap();
    v["axes"]["y"]["inertia"] = serde_json::json!(0.01);
    let err = MachineProfile::from_json_str(&v.to_string()).unwrap_err();
    assert!(err.message.contains("unknown field `inertia`"), "{err}");
}

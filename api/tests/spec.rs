//! Job-spec parsing and validation: each bad field gives its own clear error.

use oga_api::spec::{JobSpec, MAX_SAMPLES};
use serde_json::{json, Value};

fn valid() -> Value {
    json!({
        "name": "line",
        "machine": {"builtin": "mikron-ucp710"},
        "tool": {"torus_radius_mm": 0.0, "tube_radius_mm": 5.0},
        "trajectory": {"toolpath": {"blocks": [
            {"cutting": true, "feed_mm_min": 3000.0,
             "poses": [[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [10.0, 0.0, 0.0, 0.0, 0.0, 1.0]]}
        ]}},
        "search": {"case": "kf", "horizon": 20},
        "reference_gains": {"y": {"kp": 1.2, "kf": 0.9}}
    })
}

/// A G-code program trajectory with `field` set to `value`.
fn program_with(field: &str, value: Value) -> Value {
    let mut program = json!({"format": "gcode",
        "text": "G0 X0 Y0 Z130 A0 C0\nG1 X10 F600\n"});
    program[field] = value;
    json!({ "program": program })
}

fn error_of(doc: &Value) -> (String, String) {
    let e = match JobSpec::from_json(&doc.to_string()) {
        Err(e) => e,
        Ok(spec) => spec.validate().expect_err("the spec should be refused"),
    };
    (e.field, e.message)
}

#[test]
fn a_valid_spec_parses_validates_and_round_trips() {
    let spec = JobSpec::from_json(&valid().to_string()).unwrap();
    spec.validate().unwrap();
    let again = JobSpec::from_json(&serde_json::to_string(&spec).unwrap()).unwrap();
    assert_eq!(spec, again);
}

#[test]
fn each_bad_field_gets_its_own_error() {
    type Edit = fn(&mut Value);
    let cases: Vec<(&str, &str, Edit)> = vec![
        ("unknown top-level field", "colour", |v| {
            v["colour"] = json!("red")
        }),
        ("unknown search field", "search.horizont", |v| {
            v["search"]["horizont"] = json!(3)
        }),
        ("unknown machine", "machine.builtin", |v| {
            v["machine"] = json!({"builtin": "haas"})
        }),
        ("negative tool radius", "tool.tube_radius_mm", |v| {
            v["tool"]["tube_radius_mm"] = json!(-1.0)
        }),
        (
            "wrong pose length",
            "trajectory.toolpath.blocks[0].poses[1]",
            |v| v["trajectory"]["toolpath"]["blocks"][0]["poses"][1] = json!([1.0, 2.0, 3.0]),
        ),
        (
            "zero feed",
            "trajectory.toolpath.blocks[0].feed_mm_min",
            |v| v["trajectory"]["toolpath"]["blocks"][0]["feed_mm_min"] = json!(0.0),
        ),
        (
            "zero tool axis",
            "trajectory.toolpath.blocks[0].poses[0]",
            |v| v["trajectory"]["toolpath"]["blocks"][0]["poses"][0] = json!([0, 0, 0, 0, 0, 0]),
        ),
        ("horizon too long", "search.horizon", |v| {
            v["search"]["horizon"] = json!(1000)
        }),
        ("levels without zero", "search.levels", |v| {
            v["search"]["levels"] = json!([-1, 1])
        }),
        ("coarse levels out of order", "search.coarse_levels", |v| {
            v["search"]["coarse_levels"] = json!([8, 0, -8])
        }),
        ("unknown case", "search.case", |v| {
            v["search"]["case"] = json!("all")
        }),
        ("an unknown portfolio member", "search.members[1]", |v| {
            v["search"]["members"] = json!(["kf", "kf_fine"])
        }),
        ("members with preset paper", "search.members", |v| {
            v["search"]["preset"] = json!("paper");
            v["search"]["members"] = json!(["kf", "kf_chords"])
        }),
        ("no members", "search.members", |v| {
            v["search"]["members"] = json!([])
        }),
        ("a member named twice", "search.members[2]", |v| {
            v["search"]["members"] = json!(["kf", "kf_chords", "kf"])
        }),
        ("a member of another case", "search.members[1]", |v| {
            v["search"]["members"] = json!(["kf", "kp_chords"])
        }),
        (
            "a chords member on a job measured against the chords",
            "search.members[1]",
            |v| {
                v["search"]["objective"] = json!("chords");
                v["search"]["members"] = json!(["kf", "kf_chords"])
            },
        ),
        (
            "a chords member on setpoints given directly",
            "search.members[0]",
            |v| {
                v["search"]["members"] = json!(["kf_chords", "kf"]);
                v["trajectory"] = json!({"setpoints": {"samples": [[0,0,0,0,0],[0,0.1,0,0,0]]}})
            },
        ),
        (
            "too many approximation steps",
            "search.approximation_steps",
            |v| v["search"]["approximation_steps"] = json!(201),
        ),
        (
            "an exact evaluator beyond the combination limit",
            "search.levels",
            |v| {
                v["search"]["case"] = json!("both");
                v["search"]["axes"] = json!(["x", "y", "z", "a", "c"]);
                v["search"]["evaluator"] = json!("separable")
            },
        ),
        ("k0 out of range", "search.k0", |v| {
            v["search"]["k0"] = json!(3.0)
        }),
        ("receding step beyond N/2", "search.receding_step", |v| {
            v["search"]["receding_step"] = json!(11)
        }),
        ("KP out of range", "reference_gains.y.kp", |v| {
            v["reference_gains"]["y"]["kp"] = json!(5.0)
        }),
        ("KF out of range", "reference_gains.y.kf", |v| {
            v["reference_gains"]["y"]["kf"] = json!(-0.5)
        }),
        ("unknown axis", "reference_gains.w", |v| {
            v["reference_gains"]["w"] = json!({"kp": 1, "kf": 0})
        }),
        (
            "cutting flags of the wrong length",
            "trajectory.setpoints.cutting",
            |v| {
                v["trajectory"] = json!({"setpoints": {"samples": [[0,0,0,0,0],[0,0.1,0,0,0]], "cutting": [true]}})
            },
        ),
        (
            "a setpoint with four axes",
            "trajectory.setpoints.samples[1]",
            |v| v["trajectory"] = json!({"setpoints": {"samples": [[0,0,0,0,0],[0,0.1,0,0]]}}),
        ),
        (
            "a program with an unsupported statement",
            "trajectory.program.text",
            |v| {
                v["trajectory"] = json!({"program": {"format": "apt",
                    "text": "FEDRAT/100\nGOTO/0,0,0\nCIRCLE/0,0,0,5\n"}})
            },
        ),
        (
            "a program of an unknown format",
            "trajectory.program.format",
            |v| v["trajectory"] = json!({"program": {"format": "step", "text": ""}}),
        ),
        ("G-code without a tool", "tool", |v| {
            v.as_object_mut().unwrap().remove("tool");
            v["trajectory"] = json!({"program": {"format": "gcode",
                "text": "G1 X0 Y0 Z0 A0 C0 F100\nG1 X10\n"}})
        }),
        ("a tool that contradicts the CUTTER", "tool", |v| {
            v["trajectory"] = json!({"program": {"format": "apt",
                "text": "CUTTER/6\nFEDRAT/100\nGOTO/0,0,0\nGOTO/10,0,0\n"}})
        }),
        (
            "a path tolerance beyond a millimetre",
            "trajectory.program.path_tolerance_mm",
            |v| v["trajectory"] = program_with("path_tolerance_mm", json!(2.0)),
        ),
        (
            "a zero path tolerance",
            "trajectory.program.path_tolerance_mm",
            |v| v["trajectory"] = program_with("path_tolerance_mm", json!(0.0)),
        ),
        (
            "an orientation tolerance of 10°",
            "trajectory.program.orientation_tolerance_deg",
            |v| v["trajectory"] = program_with("orientation_tolerance_deg", json!(10.0)),
        ),
        (
            "a TCP word that is not an M word",
            "trajectory.program.tcp_on[1]",
            |v| v["trajectory"] = program_with("tcp_on", json!(["M428", "G43.4"])),
        ),
        (
            "a word that switches TCP on and off",
            "trajectory.program.tcp_off",
            |v| {
                v["trajectory"] = program_with("tcp_on", json!(["M128"]));
                v["trajectory"]["program"]["tcp_off"] = json!(["M128"]);
            },
        ),
        (
            "an offset that is not a work offset",
            "trajectory.program.work_offsets",
            |v| v["trajectory"] = program_with("work_offsets", json!({"G99": {}})),
        ),
        (
            "an offset of a kilometre",
            "trajectory.program.work_offsets.G54.x_mm",
            |v| v["trajectory"] = program_with("work_offsets", json!({"G54": {"x_mm": 1e6}})),
        ),
        (
            "an unknown offset field",
            "trajectory.program.work_offsets.G54.b_deg",
            |v| v["trajectory"] = program_with("work_offsets", json!({"G54": {"b_deg": 1.0}})),
        ),
        (
            "a start beyond the coordinate bound",
            "trajectory.program.start.a_deg",
            |v| v["trajectory"] = program_with("start", json!({"a_deg": 1e300})),
        ),
        (
            "an unknown program field",
            "trajectory.program.tolerance",
            |v| v["trajectory"] = program_with("tolerance", json!(0.01)),
        ),
        (
            "inline profile with a bad inertia",
            "machine.profile.axes.z.inertia_kg_m2",
            |v| {
                let mut p =
                    serde_json::to_value(oga_engine::profile::MachineProfile::mikron_ucp710())
                        .unwrap();
                p["axes"]["z"]["inertia_kg_m2"] = json!(-1.0);
                v["machine"] = json!({"profile": p});
            },
        ),
    ];
    for (what, field, edit) in cases {
        let mut doc = valid();
        edit(&mut doc);
        let (got, message) = error_of(&doc);
        assert_eq!(got, field, "{what}: {message}");
        assert!(!message.is_empty(), "{what}");
    }
}

#[test]
fn non_finite_numbers_and_malformed_json_are_refused() {
    // JSON has no NaN; a literal is a syntax error at its position.
    let text = valid().to_string().replace("1.2", "NaN");
    let err = JobSpec::from_json(&text).unwrap_err();
    assert!(err.message.contains("line 1"), "{err}");
    let err = JobSpec::from_json("{\"machine\": ").unwrap_err();
    assert!(err.message.contains("EOF"), "{err}");
    // Huge numbers overflow to infinity and are refused by validation.
    let text = valid().to_string().replace("3000.0", "1e400");
    assert!(JobSpec::from_json(&text).is_err());
}

#[test]
fn too_many_samples_are_refused() {
    let mut doc = valid();
    let n = MAX_SAMPLES + 1;
    doc["trajectory"] = json!({"setpoints": {"samples": vec![[0.0; 5]; n]}});
    let (field, message) = error_of(&doc);
    assert_eq!(field, "trajectory.setpoints.samples", "{message}");
}

#[test]
fn an_inline_program_plans_like_the_same_tool_path_and_brings_its_cutter() {
    let toolpath = JobSpec::from_json(&valid().to_string()).unwrap();
    let mut doc = valid();
    doc.as_object_mut().unwrap().remove("tool");
    doc["trajectory"] = json!({"program": {"format": "apt",
        "text": "CUTTER/10,5\nFEDRAT/3000\nGOTO/0,0,0\nGOTO/10,0,0\n"}});
    let program = JobSpec::from_json(&doc.to_string()).unwrap();
    let profile = program.validate().unwrap();
    assert_eq!(program.tool(&profile), toolpath.tool(&profile));
    assert_eq!(
        program.prepare_trajectory(&profile).unwrap(),
        toolpath.prepare_trajectory(&profile).unwrap()
    );
}

#[test]
fn a_programs_stated_tolerance_wins_over_the_jobs_and_the_jobs_over_the_default() {
    let plan_of = |text: &str, job: Option<f64>| {
        let mut doc = valid();
        let mut program = json!({"format": "apt", "text": text});
        if let Some(t) = job {
            program["path_tolerance_mm"] = json!(t);
        }
        doc["trajectory"] = json!({ "program": program });
        let spec = JobSpec::from_json(&doc.to_string()).unwrap();
        let profile = spec.validate().unwrap();
        let prepared = spec.prepare(&profile).unwrap();
        prepared.plan.unwrap().tolerance.unwrap().position_mm
    };
    let moves = "FEDRAT/3000\nGOTO/0,0,0\nGOTO/10,0,0\nGOTO/20,1,0\n";
    assert_eq!(plan_of(moves, None), 0.01);
    assert_eq!(plan_of(moves, Some(0.003)), 0.003);
    let stated = format!("INTOL/0.002\nOUTTOL/0.004\n{moves}");
    assert_eq!(plan_of(&stated, Some(0.003)), 0.004);
    // A stated tolerance below the planner's range is raised to it.
    let tight = format!("TOLER/0.00001\n{moves}");
    assert_eq!(plan_of(&tight, None), 1e-4);
}

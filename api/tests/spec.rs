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

//! Schedule exports: every format reads back to the same schedule, and the LinuxCNC stream is
//! resampled by holding each IPO sample's gains over its servo ticks.

use oga_api::export::{hal_snippet, halstreamer, read_halstreamer, servo_ticks, JointMap};
use oga_api::wire::{ScheduleDoc, ScheduleRow};
use oga_engine::axis::Axis;

/// Eight IPO samples of Y and A with gains that change every sample.
fn schedule() -> ScheduleDoc {
    ScheduleDoc {
        ipo_period_s: 0.006,
        axes: vec![Axis::Y, Axis::A],
        kp_unit: "(m/min)/mm for X Y Z, (rad/min)/mrad for A C".into(),
        rows: (0..8)
            .map(|k| ScheduleRow {
                t_s: k as f64 * 0.006,
                s_mm: k as f64 * 0.1 + 1.0 / 3.0,
                gains: vec![
                    [1.2 + 0.001 * k as f64, 0.9 - 0.002 * k as f64],
                    [1.0 + 0.003 * k as f64, 0.5 + 0.001 * k as f64],
                ],
            })
            .collect(),
    }
}

#[test]
fn csv_and_json_read_back_to_the_same_schedule() {
    let doc = schedule();
    assert_eq!(ScheduleDoc::from_csv(&doc.to_csv()).unwrap(), doc);
    let json = serde_json::to_string(&doc).unwrap();
    assert_eq!(serde_json::from_str::<ScheduleDoc>(&json).unwrap(), doc);
}

#[test]
fn the_halstreamer_file_holds_each_sample_over_its_servo_ticks() {
    let doc = schedule();
    let map = JointMap::parse("y=1, a:3").unwrap();
    let text = halstreamer(&doc, 0.001, &map).unwrap();
    assert!(text.lines().next().unwrap().contains("0.001 s"));
    let ticks: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(' ').map(|v| v.parse().unwrap()).collect())
        .collect();
    // Duration 7 × 6 ms over a 1 ms servo period.
    assert_eq!(ticks.len(), 42);
    assert_eq!(servo_ticks(&doc, 0.001), 42);
    for (i, t) in ticks.iter().enumerate() {
        // Ticks 0…5 lie in the interval that ends at sample 1, and so on.
        let k = i / 6 + 1;
        let [kp, kf] = doc.rows[k].gains[0];
        assert!((t[0] - kp * 1000.0 / 60.0).abs() < 1e-12, "tick {i}");
        assert_eq!(t[1], kf, "tick {i}");
        assert_eq!(t[3], doc.rows[k].gains[1][1], "tick {i}");
    }
    // A servo period that does not divide Ts: still held, still duration / period lines.
    let odd = halstreamer(&doc, 0.0025, &map).unwrap();
    assert_eq!(odd.lines().filter(|l| !l.starts_with('#')).count(), 17);
}

#[test]
fn the_halstreamer_file_reads_back_to_the_schedule_of_its_axes() {
    let doc = schedule();
    let map = JointMap::parse("y=1,a=3").unwrap();
    for servo in [0.001, 0.002, 0.006, 0.0025] {
        let back =
            read_halstreamer(&halstreamer(&doc, servo, &map).unwrap(), servo, &map, &doc).unwrap();
        assert_eq!(back.axes, doc.axes);
        // Sample 0 (the start at rest) is played by no interval: it reads back as sample 1.
        for (k, (a, b)) in back.rows.iter().zip(&doc.rows).enumerate().skip(1) {
            for (g, h) in a.gains.iter().zip(&b.gains) {
                assert!((g[0] - h[0]).abs() < 1e-12, "servo {servo} sample {k}");
                assert_eq!(g[1], h[1], "servo {servo} sample {k}");
            }
        }
    }
}

#[test]
fn the_hal_snippet_streams_one_float_pin_per_gain_into_the_mapped_pids() {
    let doc = schedule();
    let map = JointMap::parse("y=1,a=3").unwrap();
    let hal = hal_snippet(&doc, 0.001, &map, "part.halstreamer").unwrap();
    assert!(hal.contains("loadrt streamer depth=42 cfg=ffff\n"), "{hal}");
    assert!(hal.contains("addf streamer.0 servo-thread"));
    for line in [
        "net oga-y-pgain streamer.0.pin.0 => pid.1.Pgain",
        "net oga-y-ff1 streamer.0.pin.1 => pid.1.FF1",
        "net oga-a-pgain streamer.0.pin.2 => pid.3.Pgain",
        "net oga-a-ff1 streamer.0.pin.3 => pid.3.FF1",
    ] {
        assert!(hal.contains(line), "{line} missing from\n{hal}");
    }
    assert!(hal.contains("100 %"), "the feed-override limit is stated");
}

#[test]
fn bad_joint_maps_and_servo_periods_name_their_field() {
    for bad in ["", "y", "w=1", "y=16", "y=1,y=2", "y=1,z=1"] {
        assert_eq!(JointMap::parse(bad).unwrap_err().field, "joints", "{bad:?}");
    }
    let doc = schedule();
    let map = JointMap::parse("y=1").unwrap();
    for servo in [0.0, -0.001, f64::NAN, 0.01] {
        let e = halstreamer(&doc, servo, &map).unwrap_err();
        assert_eq!(e.field, "servo_period_s", "{servo}");
    }
    let e = halstreamer(&doc, 0.001, &JointMap::parse("z=2").unwrap()).unwrap_err();
    assert_eq!(e.field, "joints");
}

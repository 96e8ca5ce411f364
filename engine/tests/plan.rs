//! Feedrate planner (docs/model.md §10) and the `wave` geometry (docs/model.md §11).

use oga_engine::kinematics::{ikt, Pose};
use oga_engine::plan::{check_limits, limits, plan, PlannedTrajectory, Toolpath, ToolpathBlock};
use oga_engine::profile::MachineProfile;
use oga_engine::wave::{self, WaveOptions};
use oga_engine::Vector3;

fn feed(p: &PlannedTrajectory, profile: &MachineProfile) -> Vec<f64> {
    let ts = profile.ipo_period_s;
    let table = profile.table_height_mm;
    p.setpoints
        .windows(2)
        .map(|w| {
            let a = oga_engine::kinematics::fkt_joints(table, &w[0]).cl;
            let b = oga_engine::kinematics::fkt_joints(table, &w[1]).cl;
            (b - a).norm() / ts
        })
        .collect()
}

fn assert_limits_and_rest(p: &PlannedTrajectory, profile: &MachineProfile) {
    let lim = limits(profile);
    let violations = check_limits(&p.setpoints, profile.ipo_period_s, &lim);
    assert!(
        violations.is_empty(),
        "limit violations: {:?}",
        &violations[..violations.len().min(5)]
    );
    let f = feed(p, profile);
    let programmed = p.programmed_feed_mm_s[0];
    assert!(f[0] < 0.01 * programmed, "starts at {} mm/s", f[0]);
    assert!(
        f[f.len() - 1] < 0.01 * programmed,
        "ends at {} mm/s",
        f[f.len() - 1]
    );
}

fn line(from: [f64; 3], to: [f64; 3], step: f64) -> Vec<[f64; 6]> {
    let (a, b) = (Vector3::from(from), Vector3::from(to));
    let n = ((b - a).norm() / step).ceil() as usize;
    (0..=n)
        .map(|i| {
            let p = a + (b - a) * (i as f64 / n as f64);
            [p.x, p.y, p.z, 0.0, 0.0, 1.0]
        })
        .collect()
}

#[test]
fn wave_plan_meets_every_axis_limit_and_rests_at_both_ends() {
    let profile = MachineProfile::mikron_ucp710();
    for passes in [1, 3] {
        let p = plan(
            &profile,
            &wave::toolpath(&WaveOptions {
                passes,
                ..Default::default()
            }),
        )
        .unwrap();
        assert_limits_and_rest(&p, &profile);
    }
}

#[test]
fn a_sharp_corner_meets_every_axis_limit() {
    let profile = MachineProfile::mikron_ucp710();
    let mut poses = line([0.0, 0.0, 0.0], [40.0, 0.0, 0.0], 0.5);
    poses.extend(
        line([40.0, 0.0, 0.0], [40.0, 40.0, 0.0], 0.5)
            .into_iter()
            .skip(1),
    );
    let path = Toolpath::new(vec![ToolpathBlock::new(true, 3000.0, poses)]);
    let p = plan(&profile, &path).unwrap();
    assert_limits_and_rest(&p, &profile);
}

#[test]
fn a_long_straight_line_reaches_the_programmed_feed() {
    let profile = MachineProfile::mikron_ucp710();
    let path = Toolpath::new(vec![ToolpathBlock::new(
        true,
        3000.0,
        line([0.0, 0.0, 0.0], [300.0, 0.0, 0.0], 5.0),
    )]);
    let p = plan(&profile, &path).unwrap();
    assert_limits_and_rest(&p, &profile);
    let top = feed(&p, &profile).into_iter().fold(0.0, f64::max);
    assert!((top - 50.0).abs() < 0.01 * 50.0, "top feed {top} mm/s");
}

#[test]
fn wave_profile_has_the_design_curvature_radius() {
    let r = (0..=100_000)
        .map(|i| wave::curvature_radius(100.0 * i as f64 / 100_000.0))
        .fold(f64::INFINITY, f64::min);
    assert!((r - 20.7).abs() < 0.1, "smallest curvature radius {r} mm");
}

#[test]
fn wave_forward_pass_has_the_design_a_span_and_length() {
    let profile = MachineProfile::mikron_ucp710();
    let path = wave::toolpath(&WaveOptions::default());
    let poses = &path.blocks[0].poses;
    let length: f64 = poses
        .windows(2)
        .map(|w| {
            (Vector3::new(w[1][0], w[1][1], w[1][2]) - Vector3::new(w[0][0], w[0][1], w[0][2]))
                .norm()
        })
        .sum();
    assert!((length - 103.6).abs() < 0.1, "CL path length {length} mm");
    let mut prev = (0.0, 0.0);
    let a: Vec<f64> = poses
        .iter()
        .map(|p| {
            let pose = Pose {
                cl: Vector3::new(p[0], p[1], p[2]),
                u: Vector3::new(p[3], p[4], p[5]),
            };
            let q = ikt(profile.table_height_mm, &pose, prev);
            prev = (q[3], q[4]);
            assert!(q[4].abs() < 1e-12, "C must stay 0 in the YZ plane");
            q[3].to_degrees()
        })
        .collect();
    let (lo, hi) = a
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    assert!(
        (lo + 22.5).abs() < 0.2 && (hi - 33.7).abs() < 0.2,
        "A spans {lo:.2}° … {hi:.2}°"
    );
    // The A speed limit holds the feed near 32 mm/s in the tightest zone.
    let v_a = profile.axes.a.v_max;
    let mut s_prev = 0.0;
    let mut tightest = f64::INFINITY;
    for (i, w) in poses.windows(2).enumerate() {
        let ds = (Vector3::new(w[1][0], w[1][1], w[1][2])
            - Vector3::new(w[0][0], w[0][1], w[0][2]))
        .norm();
        let da = (a[i + 1] - a[i]).to_radians().abs();
        tightest = tightest.min(v_a * ds / da);
        s_prev += ds;
    }
    assert!(s_prev > 0.0);
    assert!(
        (tightest - 32.0).abs() < 1.5,
        "A-limited feed {tightest} mm/s"
    );
}

#[test]
fn wave_contact_points_meet_the_cam_tolerance() {
    let steps = wave::steps_for_tolerance(1e-4);
    // Largest sag of a chord between consecutive contact points.
    let mut worst: f64 = 0.0;
    for i in 0..steps {
        let (y0, y1) = (
            100.0 * i as f64 / steps as f64,
            100.0 * (i + 1) as f64 / steps as f64,
        );
        let (z0, z1) = (wave::height(y0).0, wave::height(y1).0);
        for j in 1..16 {
            let t = j as f64 / 16.0;
            let y = y0 + t * (y1 - y0);
            // Perpendicular distance of the curve point to the chord.
            let (dy, dz) = (y1 - y0, z1 - z0);
            let (py, pz) = (y - y0, wave::height(y).0 - z0);
            worst = worst.max((py * dz - pz * dy).abs() / (dy * dy + dz * dz).sqrt());
        }
    }
    assert!(worst < 1e-4, "chordal error {worst} mm");
}

#[test]
fn a_path_the_machine_would_need_hours_to_run_is_refused_with_an_error_not_an_allocation() {
    // The programmed feed is fine; a profile this slow (1 µm/s on every linear axis) would need
    // 28 hours for 100 mm. The planner knows the duration before it builds the time law.
    let mut slow = MachineProfile::mikron_ucp710();
    for axis in [
        oga_engine::axis::Axis::X,
        oga_engine::axis::Axis::Y,
        oga_engine::axis::Axis::Z,
    ] {
        slow.axes[axis].v_max = 1e-3;
    }
    let path = Toolpath::new(vec![ToolpathBlock::new(
        true,
        3000.0,
        line([0.0, 0.0, 0.0], [100.0, 0.0, 0.0], 1.0),
    )]);
    let err = plan(&slow, &path).unwrap_err();
    assert!(err.field.starts_with("blocks"), "{err}");
    assert!(err.message.contains("samples"), "{err}");
}

#[test]
fn feeds_coordinates_and_durations_beyond_the_bounds_name_their_field() {
    let profile = MachineProfile::mikron_ucp710();
    let ok = line([0.0, 0.0, 0.0], [10.0, 0.0, 0.0], 1.0);
    let cases = [
        (1e-300, ok.clone(), "blocks[0].feed_mm_min"),
        (0.5, ok.clone(), "blocks[0].feed_mm_min"),
        (2e6, ok.clone(), "blocks[0].feed_mm_min"),
        (
            3000.0,
            line([0.0, 0.0, 0.0], [1e9, 0.0, 0.0], 1e8),
            "blocks[0].poses[1]",
        ),
        (
            1.0,
            line([0.0, 0.0, 0.0], [10_000.0, 0.0, 0.0], 100.0),
            "blocks",
        ),
    ];
    for (feed, poses, field) in cases {
        let path = Toolpath::new(vec![ToolpathBlock::new(true, feed, poses)]);
        let err = path.validate_for(profile.ipo_period_s).unwrap_err();
        assert_eq!(err.field, field, "{feed} mm/min: {err}");
        assert_eq!(plan(&profile, &path).unwrap_err().field, field);
    }
}

/// Three quarters of a circle of radius 20 mm in XY at 6 m/min: 0.6 mm per 6 ms sample, so the
/// 6 ms polyline lies `0.6² / (8·20)` = 2.25 µm inside the circle at its chords' middles.
#[test]
fn the_dense_path_passes_through_the_setpoints_and_follows_the_curve_between_them() {
    use oga_engine::contour::{DenseReference, ReferencePath, Window};
    use oga_engine::kinematics::fkt_joints;
    let profile = MachineProfile::mikron_ucp710();
    let table = profile.table_height_mm;
    let radius = 20.0;
    let poses: Vec<[f64; 6]> = (0..=600)
        .map(|i| {
            let a = 1.5 * std::f64::consts::PI * i as f64 / 600.0;
            [radius * a.cos(), radius * a.sin(), 0.0, 0.0, 0.0, 1.0]
        })
        .collect();
    let tp = Toolpath::new(vec![ToolpathBlock::new(true, 6000.0, poses)]);
    let planned = plan(&profile, &tp).unwrap();
    let per_sample = 10;
    let dense = oga_engine::plan::dense_path(&profile, &tp, per_sample).unwrap();
    assert_eq!(dense.len(), (planned.setpoints.len() - 1) * per_sample + 1);
    for (k, q) in planned.setpoints.iter().enumerate() {
        assert_eq!(dense[k * per_sample], *q, "sample {k}");
    }
    let off_circle = dense
        .iter()
        .map(|q| (fkt_joints(table, q).cl.xy().norm() - radius).abs())
        .fold(0.0, f64::max);
    assert!(off_circle < 1e-6, "{off_circle} mm off the circle");

    let tool = wave::tool(&WaveOptions::default());
    let n = planned.setpoints.len();
    let coarse = ReferencePath::new(table, &tool, &planned.setpoints);
    let fine = DenseReference::new(table, &tool, dense.clone(), per_sample, n);
    let fine_cc = &fine.path().cc;
    // Sag of a chord `c` of a circle of radius `r`: c²/(8r) (the contact path is the circle moved
    // down by the ball's radius).
    let cc = coarse.cc.points();
    let expected: Vec<f64> = (0..n)
        .map(|k| {
            if k == 0 {
                0.0
            } else {
                (cc[k] - cc[k - 1]).norm_squared() / (8.0 * radius)
            }
        })
        .collect();
    let fast: Vec<usize> = (1..n)
        .filter(|&k| (cc[k] - cc[k - 1]).norm() > 0.3)
        .collect();
    assert!(
        fast.len() > 100,
        "{} samples faster than 50 mm/s",
        fast.len()
    );
    // Where the tool moves, the feed direction (Eq. 6, one sample either side) and so the contact
    // point of every sample are the same on both paths.
    for k in fast.iter().copied().filter(|k| fast.contains(&(k + 1))) {
        assert_eq!(
            fine_cc.points()[k * per_sample],
            cc[k],
            "the contact point of sample {k}"
        );
    }
    let sag = fine.chord_sag();
    for &k in &fast {
        assert!(
            (sag[k] / expected[k] - 1.0).abs() < 0.01,
            "sample {k}: sag {} µm, expected {} µm",
            sag[k] * 1e3,
            expected[k] * 1e3
        );
    }
    // A tool exactly on the path, half-way between two samples: off the polyline by the sag, on
    // the dense path.
    let window = Window {
        behind: 2,
        ahead: 2,
    };
    let on_path: Vec<_> = (0..n)
        .map(|k| fine_cc.points()[k.saturating_sub(1) * per_sample + per_sample / 2])
        .collect();
    let dense_errors = fine.contour_errors(&on_path, window);
    for &k in &fast {
        let polyline = coarse.contour_error(&on_path[k], k, window).abs();
        assert!(
            (polyline / expected[k] - 1.0).abs() < 0.01,
            "sample {k}: {} µm off the polyline, expected {} µm",
            polyline * 1e3,
            expected[k] * 1e3
        );
        assert!(
            dense_errors[k].abs() < 1e-9,
            "sample {k}: {} mm",
            dense_errors[k]
        );
    }
}

//! Contact point and contour error (Eqs. 4–6, 13).

use oga_engine::contour::{evaluate, ReferencePath, Window};
use oga_engine::kinematics::fkt_joints;
use oga_engine::plan::plan;
use oga_engine::profile::MachineProfile;
use oga_engine::tool::Tool;
use oga_engine::wave::{self, WaveOptions};

const WINDOW: Window = Window {
    behind: 50,
    ahead: 25,
};

fn wave_reference() -> (
    MachineProfile,
    Vec<[f64; 5]>,
    Vec<bool>,
    Tool,
    ReferencePath,
) {
    let profile = MachineProfile::mikron_ucp710();
    let options = WaveOptions::default();
    let planned = plan(&profile, &wave::toolpath(&options)).unwrap();
    let tool = wave::tool(&options);
    let reference = ReferencePath::new(profile.table_height_mm, &tool, &planned.setpoints);
    (profile, planned.setpoints, planned.cutting, tool, reference)
}

#[test]
fn ball_end_contact_point_is_the_ball_centre_minus_r_times_n() {
    let (_, _, _, tool, reference) = wave_reference();
    let r = tool.tube_radius_mm;
    for k in (10..reference.len() - 10).step_by(37) {
        let centre = reference.cl.points()[k] + r * reference.u[k];
        let expected = centre - r * reference.n[k];
        assert!(
            (reference.cc.points()[k] - expected).norm() < 1e-12,
            "sample {k}"
        );
    }
}

#[test]
fn the_reference_contact_path_lies_on_the_wave_surface() {
    let (_, _, cutting, _, reference) = wave_reference();
    let mut worst: f64 = 0.0;
    for k in (0..reference.len()).filter(|&k| cutting[k]) {
        let p = reference.cc.points()[k];
        let (h, _, _) = wave::height(p.y);
        worst = worst.max((p.z - h).abs());
    }
    // Eq. 6 takes the feed direction of the tool-tip path for that of the contact path, which the
    // paper accepts for tools small against the curvature; on `wave` the estimated contact points
    // stay within 1 µm of the true surface (0.85 µm measured).
    assert!(
        worst < 1e-3,
        "contact points lie {worst} mm off the surface"
    );
}

#[test]
fn a_path_offset_along_the_normal_has_that_signed_contour_error() {
    let (profile, setpoints, cutting, tool, reference) = wave_reference();
    let n = reference.len();
    for d in [0.010, -0.004] {
        let cl: Vec<_> = (0..n)
            .map(|k| reference.cl.points()[k] + d * reference.n[k])
            .collect();
        for k in (30..n - 30).filter(|&k| cutting[k]) {
            let cc = reference.simulated_contact(
                &tool,
                k,
                &cl[k - 1],
                &cl[k],
                &cl[k + 1],
                &reference.u[k],
            );
            let eps = reference.contour_error(&cc, k, WINDOW);
            assert!(
                (eps - d).abs() < 1e-3 * d.abs() + 1e-7,
                "sample {k}: ε_C = {eps} for an offset of {d} (positive = material left)"
            );
        }
    }
    // And the reference against itself gives zero.
    let errors = evaluate(
        &reference,
        profile.table_height_mm,
        &tool,
        &setpoints,
        WINDOW,
    );
    let worst = errors.eps_c.iter().map(|e| e.abs()).fold(0.0, f64::max);
    assert!(worst < 1e-9, "reference against itself: {worst} mm");
}

#[test]
fn a_lagging_point_on_the_path_has_no_contour_error_but_tracking_error() {
    let (profile, setpoints, cutting, tool, reference) = wave_reference();
    // The simulated machine one sample behind the reference: on the path, but late.
    let mut late = setpoints.clone();
    late.rotate_right(1);
    late[0] = setpoints[0];
    let errors = evaluate(&reference, profile.table_height_mm, &tool, &late, WINDOW);
    let mid: Vec<usize> = (50..setpoints.len() - 50).filter(|&k| cutting[k]).collect();
    let eps = mid
        .iter()
        .map(|&k| errors.eps_c[k].abs())
        .fold(0.0, f64::max);
    let et = mid.iter().map(|&k| errors.e_t[k]).fold(0.0, f64::max);
    assert!(eps < 2e-4, "ε_C of a lagging point: {eps} mm");
    assert!(et > 0.05, "e_t of a lagging point: {et} mm");
    let _ = fkt_joints(profile.table_height_mm, &late[0]);
}

#[test]
fn flat_and_toric_contact_points_follow_eq_5() {
    use oga_engine::Vector3;
    let cl = Vector3::new(0.0, 0.0, 0.0);
    let u = Vector3::new(0.0, 0.0, 1.0);
    let n = Vector3::new(0.0, -(0.2f64).sin(), (0.2f64).cos());
    let flat = Tool {
        torus_radius_mm: 6.0,
        tube_radius_mm: 0.0,
    };
    let cc = flat.contact_point(&cl, &u, &n);
    // The flat end touches on its rim, on the side the normal leans to.
    // The surface rises towards +y (normal leaning to −y): the rim touches at +y.
    assert!((cc - Vector3::new(0.0, 6.0, 0.0)).norm() < 1e-12, "{cc:?}");
    let toric = Tool {
        torus_radius_mm: 4.0,
        tube_radius_mm: 2.0,
    };
    let cc = toric.contact_point(&cl, &u, &n);
    let expected = cl - 2.0 * (n - u) + Vector3::new(0.0, 4.0, 0.0);
    assert!((cc - expected).norm() < 1e-12);
}

//! FKT and IKT of the table-table A/C machine.

use oga_engine::kinematics::{fkt_joints, ikt, Pose};
use oga_engine::Vector3;
use proptest::prelude::*;

const TABLE: f64 = 120.0;

proptest! {
    #[test]
    fn ikt_of_fkt_is_the_identity_inside_the_travel(
        x in -300.0..300.0f64, y in -250.0..250.0f64, z in -200.0..200.0f64,
        a in -1.9..1.9f64, c in -3.1..3.1f64,
    ) {
        prop_assume!(a.abs() > 1e-3);
        let q = [x, y, z, a, c];
        let pose = fkt_joints(TABLE, &q);
        // The previous sample sits close to q on the same branch.
        let back = ikt(TABLE, &pose, (a + 0.01, c - 0.01));
        for i in 0..5 {
            prop_assert!((back[i] - q[i]).abs() < 1e-9, "joint {i}: {} vs {}", back[i], q[i]);
        }
    }

    #[test]
    fn fkt_of_ikt_returns_the_pose(
        px in -100.0..100.0f64, py in -100.0..100.0f64, pz in -50.0..80.0f64,
        ux in -1.0..1.0f64, uy in -1.0..1.0f64, uz in 0.2..1.0f64,
    ) {
        let u = Vector3::new(ux, uy, uz).normalize();
        let pose = Pose { cl: Vector3::new(px, py, pz), u };
        let q = ikt(TABLE, &pose, (0.3, 0.5));
        let back = fkt_joints(TABLE, &q);
        prop_assert!((back.cl - pose.cl).norm() < 1e-9);
        prop_assert!((back.u - pose.u).norm() < 1e-12);
    }
}

#[test]
fn a_tool_axis_in_the_yz_plane_gives_c_zero_and_a_signed_a() {
    for angle in [-0.4_f64, -0.1, 0.2, 0.5] {
        let pose = Pose {
            cl: Vector3::new(1.0, 2.0, 3.0),
            u: Vector3::new(0.0, angle.sin(), angle.cos()),
        };
        let q = ikt(TABLE, &pose, (0.0, 0.0));
        assert!(q[4].abs() < 1e-12, "C = {}", q[4]);
        assert!((q[3] - angle).abs() < 1e-12, "A = {} for {angle}", q[3]);
    }
}

#[test]
fn near_a_zero_the_previous_c_is_held() {
    let pose = Pose {
        cl: Vector3::new(0.0, 0.0, 0.0),
        u: Vector3::new(0.0, 0.0, 1.0),
    };
    let q = ikt(TABLE, &pose, (0.001, 1.25));
    assert_eq!(q[4], 1.25);
    assert!(q[3].abs() < 1e-12);
}

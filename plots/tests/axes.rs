//! The plots show every tuned axis: one panel per axis in the schedule overview, and each axis's
//! own plots, for five tuned axes as for three.

use oga_api::figures::{AxisFigures, Figures};
use oga_engine::axis::Axis;

fn figures(axes: &[Axis]) -> Figures {
    let n = 200;
    let ramp = |scale: f32| {
        (0..n)
            .map(|k| scale * k as f32 / n as f32)
            .collect::<Vec<f32>>()
    };
    Figures {
        ipo_period_s: 0.006,
        s_mm: ramp(100.0),
        cutting: vec![true; n],
        eps_c_ref_um: ramp(10.0),
        eps_c_oga_um: ramp(1.0),
        feed_programmed_mm_s: vec![50.0; n],
        feed_planned_mm_s: ramp(50.0),
        axes: axes
            .iter()
            .map(|&axis| AxisFigures {
                axis,
                unit: if axis.is_rotary() { "rad" } else { "mm" }.to_string(),
                kp: ramp(2.0),
                kf: ramp(1.0),
                velocity: ramp(1.0),
                acceleration: ramp(1.0),
                jerk: ramp(1.0),
                current_a: ramp(1.0),
                current_change_a: ramp(0.1),
                limits: [2.0, 2.0, 2.0, 2.0, 0.2],
            })
            .collect(),
    }
}

#[test]
fn the_schedule_overview_has_one_panel_per_tuned_axis_and_every_axis_its_own_plots() {
    for axes in [&[Axis::Y, Axis::Z, Axis::A][..], &Axis::ALL[..]] {
        let plots = oga_plots::all(&figures(axes)).unwrap();
        let overview = plots.iter().find(|p| p.name == "gain-schedule").unwrap();
        assert!(overview
            .title
            .contains(&format!("{} tuned axes", axes.len())));
        for axis in Axis::ALL {
            let label = format!("{}: KP, KF", axis.name().to_uppercase());
            assert_eq!(
                overview.svg.contains(&label),
                axes.contains(&axis),
                "{label} in the overview of {axes:?}"
            );
            for stem in ["gains", "kinematics", "current"] {
                let name = format!("{stem}-{}", axis.name());
                assert_eq!(
                    plots.iter().any(|p| p.name == name),
                    axes.contains(&axis),
                    "{name} for {axes:?}"
                );
            }
        }
        assert_eq!(plots.len(), 4 + 3 * axes.len());
    }
}

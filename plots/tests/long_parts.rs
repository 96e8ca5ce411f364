//! A 30-minute part's page stays readable and small: 300 000 samples of five axes draw at most
//! `MAX_POINTS` points per line, the page is no larger than a short part's, and the windows
//! where OGA errs most and loses most against REF are drawn again, every sample.

use oga_api::figures::{AxisFigures, Figures, Plot};
use oga_engine::axis::Axis;
use oga_plots::{MAX_POINTS, WORST_WINDOW};

/// Sample of OGA's largest |ε_C| in [`figures`].
const PEAK: usize = 123_456;
/// First sample of the window where OGA loses against REF in [`figures`].
const LOSS: usize = 200_000;

/// `n` samples of a part that cuts everywhere but in a link at 50 000 … 50 499: OGA a third of
/// REF's error, but for a peak of 5 µm at [`PEAK`] and twice REF's error on `LOSS..LOSS + 1000`.
fn figures(n: usize) -> Figures {
    let wave = |scale: f32, period: f32| -> Vec<f32> {
        (0..n).map(|k| scale * (k as f32 / period).sin()).collect()
    };
    let eps_c_ref_um = wave(1.0, 37.0);
    let mut eps_c_oga_um: Vec<f32> = eps_c_ref_um.iter().map(|e| e / 3.0).collect();
    if n > LOSS + WORST_WINDOW {
        for k in LOSS..LOSS + WORST_WINDOW {
            eps_c_oga_um[k] = 2.0 * eps_c_ref_um[k];
        }
    }
    if n > PEAK {
        eps_c_oga_um[PEAK] = 5.0;
    }
    Figures {
        ipo_period_s: 0.006,
        s_mm: (0..n).map(|k| 0.01 * k as f32).collect(),
        cutting: (0..n).map(|k| !(50_000..50_500).contains(&k)).collect(),
        eps_c_ref_um,
        eps_c_oga_um,
        feed_programmed_mm_s: vec![50.0; n],
        feed_planned_mm_s: wave(50.0, 500.0),
        axes: Axis::ALL
            .iter()
            .map(|&axis| AxisFigures {
                axis,
                unit: if axis.is_rotary() { "rad" } else { "mm" }.to_string(),
                kp: wave(2.0, 11.0),
                kf: wave(1.0, 13.0),
                velocity: wave(1.0, 101.0),
                acceleration: wave(1.0, 53.0),
                jerk: wave(1.0, 7.0),
                current_a: wave(1.0, 29.0),
                current_change_a: wave(0.1, 3.0),
                limits: [2.0, 2.0, 2.0, 2.0, 0.2],
            })
            .collect(),
    }
}

/// Points of every `<polyline>` of an SVG.
fn polylines(svg: &str) -> Vec<usize> {
    svg.split("<polyline")
        .skip(1)
        .map(|tag| {
            let points = tag
                .split("points=\"")
                .nth(1)
                .expect("a polyline has points");
            points[..points.find('"').unwrap()]
                .split_whitespace()
                .count()
        })
        .collect()
}

fn bytes(plots: &[Plot]) -> usize {
    plots.iter().map(|p| p.svg.len()).sum()
}

#[test]
fn a_part_of_300_000_samples_draws_at_most_max_points_per_line_and_no_larger_a_page() {
    let long = oga_plots::all(&figures(300_000)).unwrap();
    for p in &long {
        let longest = polylines(&p.svg).into_iter().max().unwrap_or(0);
        assert!(
            longest <= MAX_POINTS,
            "{}: a line of {longest} points",
            p.name
        );
    }
    let short = oga_plots::all(&figures(30_000)).unwrap();
    assert!(
        bytes(&long) < bytes(&short) * 11 / 10,
        "300 000 samples draw {} bytes, 30 000 draw {}",
        bytes(&long),
        bytes(&short)
    );
    assert!(bytes(&long) < 6 << 20, "{} bytes", bytes(&long));
}

#[test]
fn a_long_part_shows_where_oga_errs_most_and_where_it_loses_most_at_full_resolution() {
    let plots = oga_plots::all(&figures(300_000)).unwrap();
    let worst = plots
        .iter()
        .find(|p| p.name == "contour-error-worst")
        .unwrap();
    let from = PEAK - WORST_WINDOW / 2;
    assert!(
        worst
            .title
            .contains(&format!("samples {from} … {}", from + WORST_WINDOW - 1)),
        "{}",
        worst.title
    );
    let loss = plots
        .iter()
        .find(|p| p.name == "contour-error-loss")
        .unwrap();
    assert!(
        loss.title
            .contains(&format!("samples {LOSS} … {}", LOSS + WORST_WINDOW - 1)),
        "{}",
        loss.title
    );
    for p in [worst, loss] {
        let full = polylines(&p.svg)
            .into_iter()
            .filter(|&n| n == WORST_WINDOW)
            .count();
        assert_eq!(full, 2, "{}: REF and OGA, every sample", p.name);
    }
    let order: Vec<&str> = plots.iter().take(3).map(|p| p.name.as_str()).collect();
    assert_eq!(
        order,
        ["contour-error", "contour-error-worst", "contour-error-loss"]
    );
}

#[test]
fn a_part_where_oga_loses_nowhere_gets_no_loss_window_and_a_short_part_no_window() {
    let f = figures(100_000);
    assert!(f.eps_c_oga_um.len() < LOSS, "no planted loss");
    let names: Vec<String> = oga_plots::all(&f)
        .unwrap()
        .into_iter()
        .map(|p| p.name)
        .collect();
    assert!(names.contains(&"contour-error-worst".to_string()));
    assert!(!names.contains(&"contour-error-loss".to_string()));
    let short: Vec<String> = oga_plots::all(&figures(MAX_POINTS))
        .unwrap()
        .into_iter()
        .map(|p| p.name)
        .collect();
    assert!(!short.iter().any(|n| n.starts_with("contour-error-")));
}

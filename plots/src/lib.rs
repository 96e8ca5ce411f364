//! # OGA plots
//!
//! The pictures of the paper for one job, drawn as SVG with `plotters` from its
//! [`Figures`](oga_api::figures::Figures): contour error along the path (Fig. 11), the signed
//! contour-error histogram (Fig. 12b), the gain schedule of every tuned axis (Fig. 9), the planned
//! feed (Fig. 7b), and each tuned axis's velocity, acceleration, jerk, motor current and current
//! change against their limits (Fig. 10). Every plot has a title, axis labels and units.
//!
//! Long series are reduced to a min/max envelope of at most [`MAX_POINTS`] points per line, so
//! peaks survive and a page's size does not grow with the part (about 3 MB for five axes); a
//! long part's worst windows are drawn again at full resolution.

mod chart;

use chart::{Line, Panel};
use oga_api::figures::{AxisFigures, Figures};

/// Largest number of points drawn per line.
pub const MAX_POINTS: usize = 2400;

pub use oga_api::figures::Plot;

const REF_COLOUR: (u8, u8, u8) = (214, 39, 40);
const OGA_COLOUR: (u8, u8, u8) = (31, 119, 180);
const LIMIT_COLOUR: (u8, u8, u8) = (90, 90, 90);

/// Every plot of a job, in page order.
pub fn all(f: &Figures) -> Result<Vec<Plot>, String> {
    let mut plots = vec![contour_error(f)?];
    plots.extend(worst_windows(f)?);
    plots.extend([histogram(f)?, feed(f)?, schedule(f)?]);
    for a in &f.axes {
        plots.push(gains(f, a)?);
    }
    for a in &f.axes {
        plots.push(kinematics(f, a)?);
        plots.push(currents(f, a)?);
    }
    Ok(plots)
}

fn time(f: &Figures) -> Vec<f64> {
    (0..f.s_mm.len())
        .map(|k| k as f64 * f.ipo_period_s)
        .collect()
}

fn wide(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// `v`, with the non-cutting samples left out of the line (NaN breaks it).
fn while_cutting(f: &Figures, v: &[f32]) -> Vec<f64> {
    v.iter()
        .zip(&f.cutting)
        .map(|(&x, &c)| if c { x as f64 } else { f64::NAN })
        .collect()
}

fn contour_error(f: &Figures) -> Result<Plot, String> {
    let s = wide(&f.s_mm);
    let title = "Contour error ε_C along the path, REF vs OGA (Fig. 11)";
    let panel = Panel {
        x_label: "arc length s (mm)",
        y_label: "ε_C (µm)",
        lines: vec![
            Line::new("REF", REF_COLOUR, &s, while_cutting(f, &f.eps_c_ref_um)),
            Line::new("OGA", OGA_COLOUR, &s, while_cutting(f, &f.eps_c_oga_um)),
        ],
        bars: vec![],
    };
    chart::render("contour-error", title, vec![panel])
}

/// Samples of each full-resolution window of a long part.
pub const WORST_WINDOW: usize = 1000;

/// A part longer than [`MAX_POINTS`] samples is drawn as an envelope; these plots show two of
/// its windows of [`WORST_WINDOW`] samples at full resolution, REF beside OGA: around OGA's
/// largest |ε_C|, and, where it is another window, the one of the grid `k·WORST_WINDOW` where
/// OGA's summed |ε_C| exceeds REF's most (none where OGA loses nowhere). Empty for a part short
/// enough to be drawn whole.
fn worst_windows(f: &Figures) -> Result<Vec<Plot>, String> {
    let n = f.s_mm.len();
    if n <= MAX_POINTS {
        return Ok(vec![]);
    }
    let mut plots = vec![];
    let largest = (0..n)
        .filter(|&k| f.cutting[k])
        .max_by(|&a, &b| f.eps_c_oga_um[a].abs().total_cmp(&f.eps_c_oga_um[b].abs()));
    let mut shown = None;
    if let Some(worst) = largest {
        let from = worst.saturating_sub(WORST_WINDOW / 2).min(n - WORST_WINDOW);
        let to = from + WORST_WINDOW;
        let title = format!(
            "Contour error at full resolution around OGA's largest |ε_C| ({})",
            span(f, from, to)
        );
        plots.push(window(f, from, to, "contour-error-worst", &title)?);
        shown = Some(from..to);
    }
    let excess = |from: usize| -> f64 {
        (from..(from + WORST_WINDOW).min(n))
            .filter(|&k| f.cutting[k])
            .map(|k| f64::from(f.eps_c_oga_um[k].abs()) - f64::from(f.eps_c_ref_um[k].abs()))
            .sum()
    };
    let lost = (0..n)
        .step_by(WORST_WINDOW)
        .map(|from| (from, excess(from)))
        .filter(|&(_, e)| e > 0.0)
        .max_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((from, _)) = lost {
        let to = (from + WORST_WINDOW).min(n);
        let overlaps = shown.is_some_and(|s| s.start < to && from < s.end);
        if !overlaps {
            let title = format!(
                "Contour error at full resolution where OGA loses most against REF ({})",
                span(f, from, to)
            );
            plots.push(window(f, from, to, "contour-error-loss", &title)?);
        }
    }
    Ok(plots)
}

/// `samples a … b, t = … s`, for a title.
fn span(f: &Figures, from: usize, to: usize) -> String {
    format!(
        "samples {from} … {}, t = {:.1} … {:.1} s",
        to - 1,
        from as f64 * f.ipo_period_s,
        (to - 1) as f64 * f.ipo_period_s
    )
}

/// REF and OGA's ε_C on samples `from..to`, every sample drawn.
fn window(f: &Figures, from: usize, to: usize, name: &str, title: &str) -> Result<Plot, String> {
    let part = |v: &[f32]| -> Vec<f64> {
        (from..to)
            .map(|k| if f.cutting[k] { v[k] as f64 } else { f64::NAN })
            .collect()
    };
    let s: Vec<f64> = f.s_mm[from..to].iter().map(|&x| x as f64).collect();
    let panel = Panel {
        x_label: "arc length s (mm)",
        y_label: "ε_C (µm)",
        lines: vec![
            Line::new("REF", REF_COLOUR, &s, part(&f.eps_c_ref_um)),
            Line::new("OGA", OGA_COLOUR, &s, part(&f.eps_c_oga_um)),
        ],
        bars: vec![],
    };
    chart::render(name, title, vec![panel])
}

fn histogram(f: &Figures) -> Result<Plot, String> {
    let cutting = |v: &[f32]| -> Vec<f64> {
        v.iter()
            .zip(&f.cutting)
            .filter(|(_, &c)| c)
            .map(|(&x, _)| x as f64)
            .collect()
    };
    let (r, o) = (cutting(&f.eps_c_ref_um), cutting(&f.eps_c_oga_um));
    let reach = r
        .iter()
        .chain(&o)
        .fold(0.0_f64, |m, v| m.max(v.abs()))
        .max(1e-3);
    let bins = 60;
    let width = 2.0 * reach / bins as f64;
    let counts = |v: &[f64]| {
        let mut c = vec![0.0; bins];
        for x in v {
            let b = (((x + reach) / width) as usize).min(bins - 1);
            c[b] += 1.0;
        }
        c
    };
    let edges: Vec<f64> = (0..=bins).map(|b| -reach + b as f64 * width).collect();
    let panel = Panel {
        x_label: "signed ε_C (µm), cutting samples",
        y_label: "samples",
        lines: vec![],
        bars: vec![
            chart::Bars::new("REF", REF_COLOUR, &edges, counts(&r)),
            chart::Bars::new("OGA", OGA_COLOUR, &edges, counts(&o)),
        ],
    };
    chart::render(
        "histogram",
        "Signed contour error ε_C, REF vs OGA (Fig. 12b)",
        vec![panel],
    )
}

fn feed(f: &Figures) -> Result<Plot, String> {
    let s = wide(&f.s_mm);
    let panel = Panel {
        x_label: "arc length s (mm)",
        y_label: "tool-tip feed (mm/s)",
        lines: vec![
            Line::new(
                "programmed",
                LIMIT_COLOUR,
                &s,
                wide(&f.feed_programmed_mm_s),
            ),
            Line::new("planned", OGA_COLOUR, &s, wide(&f.feed_planned_mm_s)),
        ],
        bars: vec![],
    };
    chart::render(
        "feed",
        "Programmed and planned feed along the path (Fig. 7b)",
        vec![panel],
    )
}

/// The schedule at a glance: one panel per tuned axis (five where five are tuned), KP and KF.
fn schedule(f: &Figures) -> Result<Plot, String> {
    let t = time(f);
    let labels: Vec<String> = f
        .axes
        .iter()
        .map(|a| format!("{}: KP, KF", a.axis.name().to_uppercase()))
        .collect();
    let panels = f
        .axes
        .iter()
        .zip(&labels)
        .map(|(a, y_label)| Panel {
            x_label: "time t (s)",
            y_label,
            lines: vec![
                Line::new("KP", OGA_COLOUR, &t, wide(&a.kp)),
                Line::new("KF", REF_COLOUR, &t, wide(&a.kf)),
            ],
            bars: vec![],
        })
        .collect();
    chart::render(
        "gain-schedule",
        &format!(
            "Gain schedule of the {} tuned axes (KP in (m/min)/mm or (rad/min)/mrad, KF dimensionless)",
            f.axes.len()
        ),
        panels,
    )
}

fn gains(f: &Figures, a: &AxisFigures) -> Result<Plot, String> {
    let t = time(f);
    let name = a.axis.name();
    let upper = name.to_uppercase();
    let kp_unit = if a.unit == "rad" {
        "(rad/min)/mrad"
    } else {
        "(m/min)/mm"
    };
    let kp_label = format!("KP {kp_unit}");
    let panels = vec![
        Panel {
            x_label: "time t (s)",
            y_label: &kp_label,
            lines: vec![Line::new("KP", OGA_COLOUR, &t, wide(&a.kp))],
            bars: vec![],
        },
        Panel {
            x_label: "time t (s)",
            y_label: "KF (–)",
            lines: vec![Line::new("KF", REF_COLOUR, &t, wide(&a.kf))],
            bars: vec![],
        },
    ];
    chart::render(
        &format!("gains-{name}"),
        &format!("Gain schedule of axis {upper} (Fig. 9)"),
        panels,
    )
}

/// A quantity's line with its ± limit lines.
fn against_limit(t: &[f64], label: &'static str, v: &[f32], limit: f64) -> Vec<Line> {
    vec![
        Line::new(label, OGA_COLOUR, t, wide(v)),
        Line::new("limit", LIMIT_COLOUR, t, vec![limit; t.len()]).dashed(),
        Line::new("", LIMIT_COLOUR, t, vec![-limit; t.len()]).dashed(),
    ]
}

fn kinematics(f: &Figures, a: &AxisFigures) -> Result<Plot, String> {
    let t = time(f);
    let u = &a.unit;
    let labels = [
        format!("velocity ({u}/s)"),
        format!("acceleration ({u}/s²)"),
        format!("jerk ({u}/s³)"),
    ];
    let series = [
        ("velocity", &a.velocity),
        ("acceleration", &a.acceleration),
        ("jerk", &a.jerk),
    ];
    let panels = series
        .iter()
        .zip(&labels)
        .enumerate()
        .map(|(q, ((name, v), y_label))| Panel {
            x_label: "time t (s)",
            y_label,
            lines: against_limit(&t, name, v, a.limits[q]),
            bars: vec![],
        })
        .collect();
    let upper = a.axis.name().to_uppercase();
    chart::render(
        &format!("kinematics-{}", a.axis.name()),
        &format!("Axis {upper} under OGA: velocity, acceleration and jerk against their limits"),
        panels,
    )
}

fn currents(f: &Figures, a: &AxisFigures) -> Result<Plot, String> {
    let t = time(f);
    let panels = vec![
        Panel {
            x_label: "time t (s)",
            y_label: "motor current (A)",
            lines: against_limit(&t, "current", &a.current_a, a.limits[3]),
            bars: vec![],
        },
        Panel {
            x_label: "time t (s)",
            y_label: "current change per Ts (A)",
            lines: against_limit(&t, "change", &a.current_change_a, a.limits[4]),
            bars: vec![],
        },
    ];
    let upper = a.axis.name().to_uppercase();
    chart::render(
        &format!("current-{}", a.axis.name()),
        &format!(
            "Axis {upper} under OGA: motor current and its change against their limits (Fig. 10)"
        ),
        panels,
    )
}

/// A fitted profile's replay of a recorded trace, for one axis (`oga-worker identify --plots`).
pub struct Replay<'a> {
    /// Axis name, e.g. `y`.
    pub axis: &'a str,
    /// True for A and C (positions in rad, errors drawn in mrad).
    pub rotary: bool,
    /// IPO period `Ts`, s.
    pub ipo_period_s: f64,
    /// Setpoints, mm or rad.
    pub setpoints: &'a [f64],
    /// Measured positions, mm or rad.
    pub measured: &'a [f64],
    /// Replayed positions, mm or rad.
    pub simulated: &'a [f64],
    /// Measured motor current, A, when the trace has one.
    pub measured_current: Option<&'a [f64]>,
    /// Replayed motor current, A.
    pub simulated_current: &'a [f64],
}

/// Measured against replayed tracking error and motor current of one axis.
pub fn replay(r: &Replay) -> Result<Plot, String> {
    let t: Vec<f64> = (0..r.setpoints.len())
        .map(|k| k as f64 * r.ipo_period_s)
        .collect();
    let error = |x: &[f64]| -> Vec<f64> {
        r.setpoints
            .iter()
            .zip(x)
            .map(|(s, x)| (s - x) * 1000.0)
            .collect()
    };
    let mut panels = vec![Panel {
        x_label: "time (s)",
        y_label: if r.rotary {
            "tracking error (mrad)"
        } else {
            "tracking error (µm)"
        },
        lines: vec![
            Line::new("measured", REF_COLOUR, &t, error(r.measured)),
            Line::new("fitted model", OGA_COLOUR, &t, error(r.simulated)).dashed(),
        ],
        bars: vec![],
    }];
    let mut current = vec![];
    if let Some(m) = r.measured_current {
        current.push(Line::new("measured", REF_COLOUR, &t, m.to_vec()));
    }
    current.push(Line::new("fitted model", OGA_COLOUR, &t, r.simulated_current.to_vec()).dashed());
    panels.push(Panel {
        x_label: "time (s)",
        y_label: "motor current (A)",
        lines: current,
        bars: vec![],
    });
    let title = format!(
        "Axis {}: recorded trace vs the fitted model's replay",
        r.axis.to_uppercase()
    );
    chart::render(&format!("identify-{}", r.axis), &title, panels)
}

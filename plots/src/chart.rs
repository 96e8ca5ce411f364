//! One SVG of stacked panels, each with lines and bars, a mesh, labels and a legend.

use crate::{Plot, MAX_POINTS};
use plotters::prelude::*;

/// A line: `y` against `x`; NaN values break it.
pub struct Line {
    pub label: &'static str,
    pub colour: (u8, u8, u8),
    pub points: Vec<Vec<(f64, f64)>>,
    pub dashed: bool,
}

impl Line {
    pub fn new(label: &'static str, colour: (u8, u8, u8), x: &[f64], y: Vec<f64>) -> Line {
        Line {
            label,
            colour,
            points: runs(x, &y).into_iter().map(envelope).collect(),
            dashed: false,
        }
    }

    pub fn dashed(mut self) -> Line {
        self.dashed = true;
        self
    }
}

/// A histogram: counts between consecutive `edges`.
pub struct Bars {
    pub label: &'static str,
    pub colour: (u8, u8, u8),
    pub edges: Vec<f64>,
    pub counts: Vec<f64>,
}

impl Bars {
    pub fn new(label: &'static str, colour: (u8, u8, u8), edges: &[f64], counts: Vec<f64>) -> Bars {
        Bars {
            label,
            colour,
            edges: edges.to_vec(),
            counts,
        }
    }
}

pub struct Panel<'a> {
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub lines: Vec<Line>,
    pub bars: Vec<Bars>,
}

impl Panel<'_> {
    /// `(x range, y range)` of everything drawn, padded a little.
    fn ranges(&self) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
        let mut x = (f64::INFINITY, f64::NEG_INFINITY);
        let mut y = (f64::INFINITY, f64::NEG_INFINITY);
        let mut add = |px: f64, py: f64| {
            x = (x.0.min(px), x.1.max(px));
            y = (y.0.min(py), y.1.max(py));
        };
        for l in &self.lines {
            for &(px, py) in l.points.iter().flatten() {
                add(px, py);
            }
        }
        for b in &self.bars {
            for (i, &c) in b.counts.iter().enumerate() {
                add(b.edges[i], 0.0);
                add(b.edges[i + 1], c);
            }
        }
        let pad = |(lo, hi): (f64, f64)| {
            if !lo.is_finite() {
                return 0.0..1.0;
            }
            // A constant line gets a span of 2 % of its value, so the labels stay distinct.
            let span = (hi - lo).max(0.02 * hi.abs().max(lo.abs()).max(1e-9));
            (lo - 0.04 * span)..(hi + 0.04 * span)
        };
        (pad(x), pad(y))
    }
}

/// Splits at NaN into runs of finite points.
fn runs(x: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![];
    let mut run = vec![];
    for (&px, &py) in x.iter().zip(y) {
        if py.is_finite() {
            run.push((px, py));
        } else if !run.is_empty() {
            out.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        out.push(run);
    }
    out
}

/// At most [`MAX_POINTS`] points: per bucket of consecutive points, its minimum and maximum in
/// their order, so peaks stay visible.
fn envelope(points: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    if points.len() <= MAX_POINTS {
        return points;
    }
    let bucket = points.len().div_ceil(MAX_POINTS / 2);
    points
        .chunks(bucket)
        .flat_map(|c| {
            let lo = c
                .iter()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("non-empty");
            let hi = c
                .iter()
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .expect("non-empty");
            if lo.0 <= hi.0 {
                [*lo, *hi]
            } else {
                [*hi, *lo]
            }
        })
        .collect()
}

const WIDTH: u32 = 960;
const PANEL_HEIGHT: u32 = 300;

/// Draws the panels stacked under one title.
pub fn render(name: &str, title: &str, panels: Vec<Panel>) -> Result<Plot, String> {
    let mut svg = String::new();
    let height = 40 + PANEL_HEIGHT * panels.len() as u32;
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let root = root
            .titled(title, ("sans-serif", 20))
            .map_err(|e| e.to_string())?;
        let areas = root.split_evenly((panels.len(), 1));
        for (area, panel) in areas.iter().zip(&panels) {
            draw_panel(area, panel).map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(Plot {
        name: name.to_string(),
        title: title.to_string(),
        svg,
    })
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (x, y) = panel.ranges();
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(72)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label)
        .y_desc(panel.y_label)
        .label_style(("sans-serif", 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for b in &panel.bars {
        let colour = RGBColor(b.colour.0, b.colour.1, b.colour.2);
        let series = chart.draw_series(b.counts.iter().enumerate().map(|(i, &c)| {
            Rectangle::new(
                [(b.edges[i], 0.0), (b.edges[i + 1], c)],
                colour.mix(0.45).filled(),
            )
        }))?;
        series.label(b.label).legend(move |(px, py)| {
            Rectangle::new([(px, py - 5), (px + 16, py + 5)], colour.mix(0.45).filled())
        });
    }
    for l in &panel.lines {
        let colour = RGBColor(l.colour.0, l.colour.1, l.colour.2);
        let style = colour.stroke_width(if l.dashed { 1 } else { 2 });
        for (i, run) in l.points.iter().enumerate() {
            let series = if l.dashed {
                chart.draw_series(DashedLineSeries::new(run.iter().copied(), 6, 4, style))?
            } else {
                chart.draw_series(LineSeries::new(run.iter().copied(), style))?
            };
            if i == 0 && !l.label.is_empty() {
                series.label(l.label).legend(move |(px, py)| {
                    PathElement::new(vec![(px, py), (px + 16, py)], colour.stroke_width(2))
                });
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

//! Stacked time-series panels (several charts over t in one SVG), the
//! series they hold, and the drawing helpers every plot shares: colours,
//! axis ranges, errors, the output directory.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use recorder::trace::TraceRow;

use super::{decimate, PlotError, Result, MAX_POINTS};

/// Width of every figure (px).
pub(super) const W: u32 = 1000;
/// Height of one panel of a stacked figure (px).
const PANEL_H: u32 = 300;

/// The colours of the series, in order.
pub(super) const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];
/// The colour of the desired attitude.
pub(super) const DESIRED: RGBColor = RGBColor(0, 0, 0);

/// Line style of a series.
#[derive(Clone, Copy)]
pub(super) enum Style {
    Solid(RGBColor),
    Dashed(RGBColor),
}

/// One named line of a panel.
pub(super) struct Series {
    name: String,
    style: Style,
    points: Vec<(f64, f64)>,
}

/// One chart of a stacked figure.
pub(super) struct Panel {
    pub(super) caption: String,
    pub(super) y_desc: String,
    pub(super) series: Vec<Series>,
}

pub(super) fn draw_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

pub(super) fn finite_range(it: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = it
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    (lo <= hi).then_some((lo, hi))
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if hi - lo < 1e-12 * (1.0 + lo.abs().max(hi.abs())) {
        let d = if lo.abs() > 0.0 { lo.abs() * 0.1 } else { 1.0 };
        (lo - d, hi + d)
    } else {
        let pad = 0.06 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

fn draw_panel(area: &DrawingArea<SVGBackend, Shift>, p: &Panel, path: &Path) -> Result<()> {
    let err = draw_err(path);
    let xr = finite_range(p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)))
        .unwrap_or((0.0, 1.0));
    let yr = finite_range(p.series.iter().flat_map(|s| s.points.iter().map(|q| q.1)))
        .unwrap_or((-1.0, 1.0));
    let (x0, x1) = if xr.1 > xr.0 { xr } else { padded(xr.0, xr.1) };
    let (y0, y1) = padded(yr.0, yr.1);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.caption, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(p.y_desc.as_str())
        .light_line_style(RGBColor(235, 235, 235))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(&err)?;
    let named = p.series.len() > 1;
    for s in &p.series {
        let pts = decimate(
            &s.points
                .iter()
                .copied()
                .filter(|q| q.0.is_finite() && q.1.is_finite())
                .collect::<Vec<_>>(),
            MAX_POINTS,
        );
        let (color, anno) = match s.style {
            Style::Solid(c) => (
                c,
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                    .map_err(&err)?,
            ),
            Style::Dashed(c) => (
                c,
                chart
                    .draw_series(DashedLineSeries::new(pts, 6, 4, c.stroke_width(2)))
                    .map_err(&err)?,
            ),
        };
        if named {
            anno.label(s.name.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        }
    }
    if named {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(&err)?;
    }
    Ok(())
}

/// Draw stacked panels into one SVG file.
pub(super) fn draw_panels(path: &Path, title: &str, panels: &[Panel]) -> Result<PathBuf> {
    if panels.is_empty()
        || panels
            .iter()
            .all(|p| p.series.iter().all(|s| s.points.is_empty()))
    {
        return Err(PlotError::Empty {
            path: path.to_path_buf(),
        });
    }
    let err = draw_err(path);
    let h = 40 + PANEL_H * panels.len() as u32;
    let root = SVGBackend::new(path, (W, h)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(&err)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, p) in areas.iter().zip(panels) {
        draw_panel(area, p, path)?;
    }
    root.present().map_err(&err)?;
    Ok(path.to_path_buf())
}

pub(super) fn series(
    rows: &[TraceRow],
    name: &str,
    style: Style,
    f: impl Fn(&TraceRow) -> f64,
) -> Series {
    Series {
        name: name.to_string(),
        style,
        points: rows.iter().map(|r| (r.t_s, f(r))).collect(),
    }
}

pub(super) const AXES: [&str; 3] = ["α", "β", "γ"];

pub(super) fn axis_panels(
    rows: &[TraceRow],
    what: &str,
    unit: &str,
    names: [&str; 3],
    f: impl Fn(&TraceRow) -> [f64; 3],
) -> Vec<Panel> {
    (0..3)
        .map(|i| Panel {
            caption: format!("{what} {}", names[i]),
            y_desc: format!("{} [{unit}]", names[i]),
            series: vec![series(rows, names[i], Style::Solid(COLORS[i]), |r| f(r)[i])],
        })
        .collect()
}

pub(super) fn ensure_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Dir {
        path: dir.to_path_buf(),
        source,
    })
}

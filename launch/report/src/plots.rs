//! SVG plots of runs (after the paper's Figs. 6–13), controller comparisons,
//! latency percentile plots and histograms.
//!
//! Only plotters' SVG backend is used, with no font features: plotters then
//! uses its built-in "naive" font metrics (a width estimate) for layout, and
//! the SVG contains plain `<text font-family="sans-serif">` elements that the
//! viewer renders with whatever sans-serif font it has. No font file is read.
//!
//! Series are decimated to at most [`MAX_POINTS`] points with a min/max
//! bucket scheme, so peaks survive decimation.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use recorder::trace::TraceRow;

/// Upper bound on the points drawn per series.
pub const MAX_POINTS: usize = 3000;

/// A plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters failed (usually an I/O error writing the SVG).
    #[error("plot {path}: {message}")]
    Draw {
        /// The SVG file.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
    /// The output directory could not be created.
    #[error("plot directory {path}: {source}")]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Nothing to plot.
    #[error("plot {path}: no data")]
    Empty {
        /// The SVG file that was not written.
        path: PathBuf,
    },
}

/// Result of the plotting functions.
pub type Result<T> = std::result::Result<T, PlotError>;

const W: u32 = 1000;
const PANEL_H: u32 = 300;

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];
const DESIRED: RGBColor = RGBColor(0, 0, 0);

/// Line style of a series.
#[derive(Clone, Copy)]
enum Style {
    Solid(RGBColor),
    Dashed(RGBColor),
}

struct Series {
    name: String,
    style: Style,
    points: Vec<(f64, f64)>,
}

struct Panel {
    caption: String,
    y_desc: String,
    series: Vec<Series>,
}

fn draw_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Reduce `pts` (sorted by x) to at most about `max` points, keeping the
/// minimum and maximum of each bucket in x order.
pub fn decimate(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if pts.len() <= max || max < 4 {
        return pts.to_vec();
    }
    let buckets = max / 2;
    let size = pts.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(buckets * 2 + 1);
    for chunk in pts.chunks(size) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = i;
            }
            if p.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    out
}

fn finite_range(it: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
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
fn draw_panels(path: &Path, title: &str, panels: &[Panel]) -> Result<PathBuf> {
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

fn series(rows: &[TraceRow], name: &str, style: Style, f: impl Fn(&TraceRow) -> f64) -> Series {
    Series {
        name: name.to_string(),
        style,
        points: rows.iter().map(|r| (r.t_s, f(r))).collect(),
    }
}

const AXES: [&str; 3] = ["α", "β", "γ"];

fn axis_panels(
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

fn ensure_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Dir {
        path: dir.to_path_buf(),
        source,
    })
}

/// Plot one run into `dir`: `disturbance.svg`, `attitude.svg`,
/// `errors.svg`, `tensions.svg`, `torques.svg`, `rates.svg`. Returns the
/// files written.
pub fn plot_run(rows: &[TraceRow], dir: &Path, title: &str) -> Result<Vec<PathBuf>> {
    ensure_dir(dir)?;
    let mut out = Vec::new();

    let p = axis_panels(
        rows,
        "wave disturbance torque",
        "N·m",
        ["Mex", "Mey", "Mez"],
        |r| r.disturbance(),
    );
    out.push(draw_panels(
        &dir.join("disturbance.svg"),
        &format!("{title}: wave disturbance torque"),
        &p,
    )?);

    let p: Vec<Panel> = (0..3)
        .map(|i| Panel {
            caption: format!("attitude {}", AXES[i]),
            y_desc: format!("{} [deg]", AXES[i]),
            series: vec![
                series(rows, "desired", Style::Dashed(DESIRED), |r| r.desired()[i]),
                series(rows, "actual", Style::Solid(COLORS[i]), |r| r.actual()[i]),
                series(rows, "estimate", Style::Solid(COLORS[4]), |r| {
                    r.estimate()[i]
                }),
            ],
        })
        .collect();
    out.push(draw_panels(
        &dir.join("attitude.svg"),
        &format!("{title}: desired vs actual attitude"),
        &p,
    )?);

    let p = axis_panels(rows, "tracking error", "deg", ["eα", "eβ", "eγ"], |r| {
        let (a, d) = (r.actual(), r.desired());
        [0, 1, 2].map(|i| crate::metrics::wrap_deg(a[i] - d[i]))
    });
    out.push(draw_panels(
        &dir.join("errors.svg"),
        &format!("{title}: tracking error"),
        &p,
    )?);

    let p = vec![Panel {
        caption: "cable tensions".into(),
        y_desc: "tension [N]".into(),
        series: (0..4)
            .map(|i| {
                series(rows, &format!("T{}", i + 1), Style::Solid(COLORS[i]), |r| {
                    r.tensions()[i]
                })
            })
            .collect(),
    }];
    out.push(draw_panels(
        &dir.join("tensions.svg"),
        &format!("{title}: cable tensions"),
        &p,
    )?);

    let p = axis_panels(rows, "control torque", "N·m", ["Mx", "My", "Mz"], |r| {
        r.torque()
    });
    out.push(draw_panels(
        &dir.join("torques.svg"),
        &format!("{title}: control torque in {{P}}"),
        &p,
    )?);

    let p = axis_panels(rows, "angular rate", "deg/s", ["ωx", "ωy", "ωz"], |r| {
        r.rate()
    });
    out.push(draw_panels(
        &dir.join("rates.svg"),
        &format!("{title}: angular rates"),
        &p,
    )?);
    Ok(out)
}

/// Plot several runs (e.g. three controllers on one scenario) on shared
/// figures: `compare_attitude.svg` (desired from the first run, actual of
/// each run) and `compare_errors.svg`.
pub fn plot_compare(runs: &[(&str, &[TraceRow])], dir: &Path) -> Result<Vec<PathBuf>> {
    ensure_dir(dir)?;
    let mut out = Vec::new();
    let att: Vec<Panel> = (0..3)
        .map(|i| {
            let mut s: Vec<Series> = Vec::new();
            if let Some((_, rows)) = runs.first() {
                s.push(series(rows, "desired", Style::Dashed(DESIRED), |r| {
                    r.desired()[i]
                }));
            }
            for (k, (name, rows)) in runs.iter().enumerate() {
                s.push(series(
                    rows,
                    name,
                    Style::Solid(COLORS[k % COLORS.len()]),
                    |r| r.actual()[i],
                ));
            }
            Panel {
                caption: format!("attitude {}", AXES[i]),
                y_desc: format!("{} [deg]", AXES[i]),
                series: s,
            }
        })
        .collect();
    out.push(draw_panels(
        &dir.join("compare_attitude.svg"),
        "attitude: controllers compared",
        &att,
    )?);
    let err: Vec<Panel> = (0..3)
        .map(|i| Panel {
            caption: format!("tracking error {}", AXES[i]),
            y_desc: format!("e{} [deg]", AXES[i]),
            series: runs
                .iter()
                .enumerate()
                .map(|(k, (name, rows))| {
                    series(rows, name, Style::Solid(COLORS[k % COLORS.len()]), |r| {
                        crate::metrics::wrap_deg(r.actual()[i] - r.desired()[i])
                    })
                })
                .collect(),
        })
        .collect();
    out.push(draw_panels(
        &dir.join("compare_errors.svg"),
        "tracking error: controllers compared",
        &err,
    )?);
    Ok(out)
}

/// Largest `1/(1-p)` drawn; 100 % maps here.
const PCT_X_MAX: f64 = 1e7;

fn pct_to_x(p: f64) -> f64 {
    let q = 1.0 - (p / 100.0);
    if q <= 1.0 / PCT_X_MAX {
        PCT_X_MAX
    } else {
        1.0 / q
    }
}

fn x_to_pct_label(x: f64) -> String {
    let p = 100.0 * (1.0 - 1.0 / x);
    if p <= 0.0 {
        "0%".into()
    } else {
        // 90, 99, 99.9, ... → as many decimals as needed.
        let digits = (-(1.0 - p / 100.0).log10() - 2.0).round().max(0.0) as usize;
        format!("{p:.digits$}%")
    }
}

/// HdrHistogram-style percentile plot: x is `1/(1-p)` on a log axis
/// (labelled 0%, 90%, 99%, 99.9%, ...), y the value in µs. Each series is
/// `(name, [(percentile 0..100, value µs)])`. 100 % is drawn at 99.99999 %.
pub fn plot_percentiles(
    series: &[(&str, Vec<(f64, f64)>)],
    path: &Path,
    title: &str,
) -> Result<PathBuf> {
    let err = draw_err(path);
    let pts = |s: &Vec<(f64, f64)>| -> Vec<(f64, f64)> {
        s.iter()
            .filter(|(p, v)| p.is_finite() && v.is_finite() && *p >= 0.0 && *p <= 100.0)
            .map(|&(p, v)| (pct_to_x(p), v))
            .collect()
    };
    let all: Vec<Vec<(f64, f64)>> = series.iter().map(|(_, s)| pts(s)).collect();
    let (_, xmax) = finite_range(all.iter().flatten().map(|q| q.0)).ok_or(PlotError::Empty {
        path: path.to_path_buf(),
    })?;
    let (_, ymax) = finite_range(all.iter().flatten().map(|q| q.1)).unwrap_or((0.0, 1.0));
    // Round the x extent up to the next decade.
    let xmax = 10f64.powf(xmax.max(10.0).log10().ceil());
    let ymax = if ymax > 0.0 { ymax * 1.1 } else { 1.0 };

    let root = SVGBackend::new(path, (W, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .margin_right(48)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((1.0..xmax).log_scale(), 0.0..ymax)
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency [µs]")
        .x_label_formatter(&|x| x_to_pct_label(*x))
        .light_line_style(RGBColor(235, 235, 235))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(&err)?;
    for (k, ((name, _), pts)) in series.iter().zip(all).enumerate() {
        let c = COLORS[k % COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                decimate(&pts, MAX_POINTS),
                c.stroke_width(2),
            ))
            .map_err(&err)?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(RGBColor(180, 180, 180))
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(&err)?;
    root.present().map_err(&err)?;
    Ok(path.to_path_buf())
}

/// Histogram of `(bucket lower edge µs, count)` with a log count axis (so
/// rare tail buckets stay visible). A bucket spans to the next bucket's
/// edge; the last one gets the previous width. Empty buckets are skipped.
pub fn plot_histogram(values_us: &[(f64, u64)], path: &Path, title: &str) -> Result<PathBuf> {
    let err = draw_err(path);
    let mut b: Vec<(f64, u64)> = values_us
        .iter()
        .copied()
        .filter(|(x, _)| x.is_finite())
        .collect();
    b.sort_by(|x, y| x.0.total_cmp(&y.0));
    if b.is_empty() {
        return Err(PlotError::Empty {
            path: path.to_path_buf(),
        });
    }
    let widths: Vec<f64> = (0..b.len())
        .map(|i| {
            if i + 1 < b.len() {
                b[i + 1].0 - b[i].0
            } else if i > 0 {
                b[i].0 - b[i - 1].0
            } else {
                1.0
            }
        })
        .collect();
    let x0 = b[0].0;
    let x1 = b[b.len() - 1].0 + widths[b.len() - 1];
    let cmax = b.iter().map(|x| x.1).max().unwrap_or(1).max(1) as f64;

    let root = SVGBackend::new(path, (W, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(&err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, (0.5..cmax * 2.0).log_scale())
        .map_err(&err)?;
    chart
        .configure_mesh()
        .x_desc("latency [µs]")
        .y_desc("count")
        .y_label_formatter(&|y| format!("{y:.0}"))
        .light_line_style(RGBColor(235, 235, 235))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(&err)?;
    chart
        .draw_series(
            b.iter()
                .zip(&widths)
                .filter(|(x, _)| x.1 > 0)
                .map(|(&(x, n), &w)| {
                    Rectangle::new([(x, 0.5), (x + w, n as f64)], COLORS[0].mix(0.8).filled())
                }),
        )
        .map_err(&err)?;
    root.present().map_err(&err)?;
    Ok(path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("stillwater-plots-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn rows(n: usize, phase: f64) -> Vec<TraceRow> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let s = (t * 3.0 + phase).sin();
                TraceRow {
                    t_s: t,
                    alpha_d_deg: if t > 2.0 { 5.0 } else { 0.0 },
                    alpha_deg: if t > 2.0 {
                        5.0 - (-(t - 2.0) * 4.0).exp() * 5.0
                    } else {
                        0.0
                    },
                    beta_deg: 0.3 * s,
                    gamma_deg: 0.1 * s,
                    alpha_est_deg: 0.01,
                    wx_dps: s,
                    mx_nm: s * 0.2,
                    t1_n: 10.0 + s,
                    t2_n: 12.0,
                    t3_n: 8.0 - s,
                    t4_n: 11.0,
                    mex_nm: 0.5 * s,
                    mey_nm: 0.2 * s,
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn decimate_bounds_points_and_keeps_extremes() {
        let pts: Vec<(f64, f64)> = (0..100_000)
            .map(|i| {
                (
                    i as f64,
                    if i == 54_321 {
                        99.0
                    } else {
                        (i as f64 * 0.01).sin()
                    },
                )
            })
            .collect();
        let d = decimate(&pts, MAX_POINTS);
        assert!(d.len() <= MAX_POINTS + 1, "{}", d.len());
        assert!(d.iter().any(|p| p.1 == 99.0));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(decimate(&pts[..10], MAX_POINTS).len(), 10);
    }

    #[test]
    fn plot_run_writes_all_figures_with_text() {
        let dir = tmpdir("run");
        let r = rows(20_000, 0.0);
        let files = plot_run(&r, &dir, "step / pid").unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "disturbance.svg",
                "attitude.svg",
                "errors.svg",
                "tensions.svg",
                "torques.svg",
                "rates.svg"
            ]
        );
        for f in &files {
            let svg = std::fs::read_to_string(f).unwrap();
            assert!(svg.starts_with("<svg"), "{}", f.display());
            assert!(svg.contains("<text"), "{}", f.display());
            assert!(svg.contains("t [s]"));
            // Decimation keeps the file size bounded (20k samples/series).
            assert!(
                svg.len() < 2_000_000,
                "{} is {} bytes",
                f.display(),
                svg.len()
            );
        }
        let att = std::fs::read_to_string(dir.join("attitude.svg")).unwrap();
        assert!(att.contains("desired") && att.contains("actual"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn plot_compare_has_all_controllers() {
        let dir = tmpdir("cmp");
        let (a, b, c) = (rows(5000, 0.0), rows(5000, 1.0), rows(5000, 2.0));
        let runs: Vec<(&str, &[TraceRow])> = vec![("pid", &a), ("smc", &b), ("adrc", &c)];
        let files = plot_compare(&runs, &dir).unwrap();
        assert_eq!(files.len(), 2);
        for f in &files {
            let svg = std::fs::read_to_string(f).unwrap();
            for name in ["pid", "smc", "adrc"] {
                assert!(svg.contains(name), "{} lacks {name}", f.display());
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn empty_input_is_an_error_not_a_panic() {
        let dir = tmpdir("empty");
        assert!(matches!(
            plot_run(&[], &dir, "x"),
            Err(PlotError::Empty { .. })
        ));
        assert!(matches!(
            plot_percentiles(&[("a", vec![])], &dir.join("p.svg"), "x"),
            Err(PlotError::Empty { .. })
        ));
        assert!(matches!(
            plot_histogram(&[], &dir.join("h.svg"), "x"),
            Err(PlotError::Empty { .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn percentile_axis_labels() {
        assert_eq!(x_to_pct_label(1.0), "0%");
        assert_eq!(x_to_pct_label(10.0), "90%");
        assert_eq!(x_to_pct_label(100.0), "99%");
        assert_eq!(x_to_pct_label(1000.0), "99.9%");
        assert_eq!(x_to_pct_label(1e5), "99.999%");
        assert_eq!(pct_to_x(100.0), PCT_X_MAX);
        assert!((pct_to_x(99.0) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn percentile_and_histogram_plots() {
        let dir = tmpdir("lat");
        let pcts: Vec<(f64, f64)> = [0.0, 50.0, 90.0, 99.0, 99.9, 99.99, 100.0]
            .iter()
            .enumerate()
            .map(|(i, &p)| (p, 20.0 + 10.0 * i as f64))
            .collect();
        let p = plot_percentiles(
            &[
                ("sensor", pcts.clone()),
                (
                    "controller",
                    pcts.iter().map(|&(p, v)| (p, v * 1.5)).collect(),
                ),
            ],
            &dir.join("pct.svg"),
            "latency percentiles",
        )
        .unwrap();
        let svg = std::fs::read_to_string(p).unwrap();
        assert!(svg.contains("99.9%") && svg.contains("sensor") && svg.contains("controller"));
        let h: Vec<(f64, u64)> = (0..50)
            .map(|i| (i as f64 * 2.0, if i == 10 { 100_000 } else { i % 3 }))
            .collect();
        let p = plot_histogram(&h, &dir.join("hist.svg"), "jitter").unwrap();
        let svg = std::fs::read_to_string(p).unwrap();
        assert!(svg.contains("<rect") && svg.contains("jitter"));
        std::fs::remove_dir_all(&dir).ok();
    }
}

//! Latency plots: HdrHistogram-style percentile curves and histograms of
//! bucket counts, both from the `.hgrm` distributions.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::panel::{draw_err, finite_range, COLORS, W};
use super::{decimate, PlotError, Result, MAX_POINTS};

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
}

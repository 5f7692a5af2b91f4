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

use std::path::PathBuf;

mod compare;
mod latency;
mod panel;
mod run;

pub use compare::plot_compare;
pub use latency::{plot_histogram, plot_percentiles};
pub use run::plot_run;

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

#[cfg(test)]
mod tests {
    use super::*;

    use recorder::trace::TraceRow;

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

//! The plots of a run directory: latency percentile curves and the tick
//! jitter histogram from the `.hgrm` files, the tracking plots from
//! `trace.csv`.

use std::path::{Path, PathBuf};

use super::all_processes;
use super::hgrm::{buckets_from_hgrm, percentile_curve, read_hgrm};
use crate::plots;

/// The files written so far and what could not be plotted.
#[derive(Default)]
struct Rendered {
    files: Vec<PathBuf>,
    warnings: Vec<String>,
}

impl Rendered {
    /// Keeps the file of a plot, or a warning about `what` if it failed.
    fn keep(&mut self, r: plots::Result<PathBuf>, what: &str) {
        match r {
            Ok(p) => self.files.push(p),
            Err(e) => self.warnings.push(format!("plot {what}: {e}")),
        }
    }
}

/// Renders the plots of a run directory: latency percentile curves
/// (`latency_e2e.svg`, `latency_input_age.svg`, `latency_compute.svg`), the
/// tick-jitter histogram (`tick_jitter_hist.svg`) and the tracking plots of
/// `stillwater sim` from the run's rows ([`crate::rows::load`]: the
/// recording, else `trace.csv`; a run `until_stopped`, its newest file).
/// Missing inputs are skipped with a message in the returned warnings.
pub fn render_plots(dir: &Path, title: &str, until_stopped: bool) -> (Vec<PathBuf>, Vec<String>) {
    let mut r = Rendered::default();
    e2e_plot(&mut r, dir, title);
    stage_plots(&mut r, dir, title);
    tick_jitter_hist(&mut r, dir, title);
    tracking_plots(&mut r, dir, title, until_stopped);
    (r.files, r.warnings)
}

/// `latency_e2e.svg`: sim-hardware's end to end latency and tick jitter.
fn e2e_plot(r: &mut Rendered, dir: &Path, title: &str) {
    let hw = "sim-hardware";
    let mut e2e = Vec::new();
    if let Some(rows) = read_hgrm(dir, hw, "e2e_latency") {
        e2e.push((
            "end to end (sample -> winch command)",
            percentile_curve(&rows),
        ));
    }
    if let Some(rows) = read_hgrm(dir, hw, "tick_jitter") {
        e2e.push(("tick jitter", percentile_curve(&rows)));
    }
    if !e2e.is_empty() {
        r.keep(
            plots::plot_percentiles(
                &e2e,
                &dir.join("latency_e2e.svg"),
                &format!("{title}: end-to-end latency and tick jitter"),
            ),
            "latency_e2e",
        );
    }
}

/// `latency_input_age.svg` and `latency_compute.svg`: one curve per stage.
fn stage_plots(r: &mut Rendered, dir: &Path, title: &str) {
    for (hist, what) in [("input_age", "input age"), ("compute", "compute time")] {
        let series: Vec<(&str, Vec<(f64, f64)>)> = all_processes()
            .into_iter()
            .filter_map(|p| read_hgrm(dir, p, hist).map(|rows| (p, percentile_curve(&rows))))
            .collect();
        if series.is_empty() {
            r.warnings.push(format!("plot {hist}: no .hgrm files"));
            continue;
        }
        r.keep(
            plots::plot_percentiles(
                &series,
                &dir.join(format!("latency_{hist}.svg")),
                &format!("{title}: {what} per stage"),
            ),
            hist,
        );
    }
}

/// `tick_jitter_hist.svg`: the tick jitter as a histogram.
fn tick_jitter_hist(r: &mut Rendered, dir: &Path, title: &str) {
    match read_hgrm(dir, "sim-hardware", "tick_jitter") {
        Some(rows) => r.keep(
            plots::plot_histogram(
                &buckets_from_hgrm(&rows, 80),
                &dir.join("tick_jitter_hist.svg"),
                &format!("{title}: tick jitter (actual - ideal wake-up)"),
            ),
            "tick_jitter_hist",
        ),
        None => r
            .warnings
            .push("plot tick_jitter_hist: no sim-hardware.tick_jitter.hgrm".into()),
    }
}

/// The tracking plots of the run's rows ([`plots::plot_run`]).
fn tracking_plots(r: &mut Rendered, dir: &Path, title: &str, until_stopped: bool) {
    match crate::rows::load(dir, until_stopped) {
        Ok(l) if !l.rows.is_empty() => match plots::plot_run(&l.rows, dir, title) {
            Ok(v) => r.files.extend(v),
            Err(e) => r.warnings.push(format!("tracking plots: {e}")),
        },
        Ok(l) => r
            .warnings
            .push(format!("tracking plots: no complete cycle in {}", l.source)),
        Err(e) => r.warnings.push(format!("tracking plots: {e}")),
    }
}

//! Comparison figures: several runs (e.g. three controllers on one
//! scenario) on shared attitude and tracking-error plots.

use std::path::{Path, PathBuf};

use recorder::trace::TraceRow;

use super::panel::{draw_panels, ensure_dir, series, Panel, Series, Style, AXES, COLORS, DESIRED};
use super::Result;

/// Plot several runs (e.g. three controllers on one scenario) on shared
/// figures: `compare_attitude.svg` (desired from the first run, actual of
/// each run) and `compare_errors.svg`.
pub fn plot_compare(runs: &[(&str, &[TraceRow])], dir: &Path) -> Result<Vec<PathBuf>> {
    ensure_dir(dir)?;
    Ok(vec![
        draw_panels(
            &dir.join("compare_attitude.svg"),
            "attitude: controllers compared",
            &attitude_panels(runs),
        )?,
        draw_panels(
            &dir.join("compare_errors.svg"),
            "tracking error: controllers compared",
            &error_panels(runs),
        )?,
    ])
}

/// Per axis: the first run's desired attitude and every run's actual one.
fn attitude_panels(runs: &[(&str, &[TraceRow])]) -> Vec<Panel> {
    (0..3)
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
        .collect()
}

/// Per axis: every run's tracking error (wrapped).
fn error_panels(runs: &[(&str, &[TraceRow])]) -> Vec<Panel> {
    (0..3)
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
        .collect()
}

//! The figures of one run (after the paper's Figs. 6–13): disturbance,
//! attitude, tracking error, cable tensions, control torque and rates.

use std::path::{Path, PathBuf};

use recorder::trace::TraceRow;

use super::panel::{
    axis_panels, draw_panels, ensure_dir, series, Panel, Style, AXES, COLORS, DESIRED,
};
use super::Result;

/// Plot one run into `dir`: `disturbance.svg`, `attitude.svg`,
/// `errors.svg`, `tensions.svg`, `torques.svg`, `rates.svg`. Returns the
/// files written.
pub fn plot_run(rows: &[TraceRow], dir: &Path, title: &str) -> Result<Vec<PathBuf>> {
    ensure_dir(dir)?;
    Ok(vec![
        draw_panels(
            &dir.join("disturbance.svg"),
            &format!("{title}: wave disturbance torque"),
            &disturbance_panels(rows),
        )?,
        draw_panels(
            &dir.join("attitude.svg"),
            &format!("{title}: desired vs actual attitude"),
            &attitude_panels(rows),
        )?,
        draw_panels(
            &dir.join("errors.svg"),
            &format!("{title}: tracking error"),
            &error_panels(rows),
        )?,
        draw_panels(
            &dir.join("tensions.svg"),
            &format!("{title}: cable tensions"),
            &tension_panels(rows),
        )?,
        draw_panels(
            &dir.join("torques.svg"),
            &format!("{title}: control torque in {{P}}"),
            &torque_panels(rows),
        )?,
        draw_panels(
            &dir.join("rates.svg"),
            &format!("{title}: angular rates"),
            &rate_panels(rows),
        )?,
    ])
}

/// The wave disturbance torque, one panel per axis.
fn disturbance_panels(rows: &[TraceRow]) -> Vec<Panel> {
    axis_panels(
        rows,
        "wave disturbance torque",
        "N·m",
        ["Mex", "Mey", "Mez"],
        |r| r.disturbance(),
    )
}

/// Desired, actual and estimated attitude, one panel per axis.
fn attitude_panels(rows: &[TraceRow]) -> Vec<Panel> {
    (0..3)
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
        .collect()
}

/// Actual minus desired attitude (wrapped), one panel per axis.
fn error_panels(rows: &[TraceRow]) -> Vec<Panel> {
    axis_panels(rows, "tracking error", "deg", ["eα", "eβ", "eγ"], |r| {
        let (a, d) = (r.actual(), r.desired());
        [0, 1, 2].map(|i| crate::metrics::wrap_deg(a[i] - d[i]))
    })
}

/// The four cable tensions in one panel.
fn tension_panels(rows: &[TraceRow]) -> Vec<Panel> {
    vec![Panel {
        caption: "cable tensions".into(),
        y_desc: "tension [N]".into(),
        series: (0..4)
            .map(|i| {
                series(rows, &format!("T{}", i + 1), Style::Solid(COLORS[i]), |r| {
                    r.tensions()[i]
                })
            })
            .collect(),
    }]
}

/// The control torque in {P}, one panel per axis.
fn torque_panels(rows: &[TraceRow]) -> Vec<Panel> {
    axis_panels(rows, "control torque", "N·m", ["Mx", "My", "Mz"], |r| {
        r.torque()
    })
}

/// The angular rates, one panel per axis.
fn rate_panels(rows: &[TraceRow]) -> Vec<Panel> {
    axis_panels(rows, "angular rate", "deg/s", ["ωx", "ωy", "ωz"], |r| {
        r.rate()
    })
}

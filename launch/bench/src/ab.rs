//! An A/B of the stack in one sitting, repeated (`--rounds N`): the stack
//! with a feature and without, run in turns, so that what the feature costs
//! is set against what the host's noise moves between two runs of the same
//! build and configuration.
//!
//! Round 1 is the bench's main stack run and the run the other way; round
//! `r ≥ 2` runs both again, the other configuration first in even rounds
//! and the main one first in odd rounds (A B, B A, A B, ...), so a drift of
//! the host over the sitting weighs on both alike.
//!
//! The cost is the difference of the medians over the rounds (with −
//! without), at p50 and at p99 of the e2e latency; the noise is the larger
//! of the two configurations' spreads (the largest minus the smallest of
//! one configuration's runs). The cost is *within the noise* when its
//! magnitude is no more than the noise: two runs of one configuration
//! differed by as much. One round gives no noise figure.

use std::path::{Path, PathBuf};

use launch_config::LaunchConfig;
use launch_report::report::Report;
use runtime::timing::Summary;
use serde::Serialize;

/// The two percentiles an A/B compares (µs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct P50P99 {
    pub p50: f64,
    pub p99: f64,
}

impl From<Summary> for P50P99 {
    fn from(s: Summary) -> Self {
        P50P99 {
            p50: s.p50,
            p99: s.p99,
        }
    }
}

/// One stack run of an A/B.
#[derive(Debug, Clone, Serialize)]
pub struct AbRun {
    /// The round (from 1).
    pub round: u32,
    /// With the feature.
    pub with: bool,
    /// The run's directory, under the bench's.
    pub dir: String,
    /// Its e2e latency (µs); none when the run measured none.
    pub e2e_us: Option<P50P99>,
    pub deadline_misses: u64,
}

/// What the rounds of an A/B say (module docs).
#[derive(Debug, Clone, Serialize)]
pub struct AbRounds {
    pub rounds: u32,
    /// Every run, in the order run.
    pub runs: Vec<AbRun>,
    /// The medians over the rounds, without the feature and with it.
    pub median_without_us: Option<P50P99>,
    pub median_with_us: Option<P50P99>,
    /// with − without, of the medians.
    pub cost_us: Option<P50P99>,
    /// The larger spread (max − min) of one configuration's runs (of
    /// those with two runs or more); none with one round.
    pub noise_us: Option<P50P99>,
    /// |cost| ≤ noise, at p50 and at p99.
    pub within_noise_p50: Option<bool>,
    pub within_noise_p99: Option<bool>,
}

impl AbRounds {
    /// The figures of `runs`, `rounds` of them.
    pub fn of(rounds: u32, runs: Vec<AbRun>) -> Self {
        let figures = |with: bool| -> Vec<P50P99> {
            runs.iter()
                .filter(|r| r.with == with)
                .filter_map(|r| r.e2e_us)
                .collect()
        };
        let (without, with) = (figures(false), figures(true));
        let median_without_us = median(&without);
        let median_with_us = median(&with);
        let cost_us = median_with_us.zip(median_without_us).map(|(a, b)| P50P99 {
            p50: a.p50 - b.p50,
            p99: a.p99 - b.p99,
        });
        let noise_us = match (spread(&without), spread(&with)) {
            (Some(a), Some(b)) => Some(P50P99 {
                p50: a.p50.max(b.p50),
                p99: a.p99.max(b.p99),
            }),
            (a, b) => a.or(b),
        };
        let within =
            |f: fn(&P50P99) -> f64| cost_us.zip(noise_us).map(|(c, n)| f(&c).abs() <= f(&n));
        AbRounds {
            rounds,
            within_noise_p50: within(|p| p.p50),
            within_noise_p99: within(|p| p.p99),
            runs,
            median_without_us,
            median_with_us,
            cost_us,
            noise_us,
        }
    }
}

/// The median of each percentile (the mean of the middle two for an even
/// count).
fn median(v: &[P50P99]) -> Option<P50P99> {
    let m = |f: fn(&P50P99) -> f64| median_of(&v.iter().map(f).collect::<Vec<f64>>());
    Some(P50P99 {
        p50: m(|p| p.p50)?,
        p99: m(|p| p.p99)?,
    })
}

/// The median of `x` (the mean of the middle two for an even count).
pub(crate) fn median_of(x: &[f64]) -> Option<f64> {
    let mut x = x.to_vec();
    x.sort_by(f64::total_cmp);
    let n = x.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(x[n / 2]),
        _ => Some(0.5 * (x[n / 2 - 1] + x[n / 2])),
    }
}

/// max − min of each percentile; none for fewer than two runs.
fn spread(v: &[P50P99]) -> Option<P50P99> {
    if v.len() < 2 {
        return None;
    }
    let s = |f: fn(&P50P99) -> f64| {
        let x = v.iter().map(f);
        x.clone().fold(f64::MIN, f64::max) - x.fold(f64::MAX, f64::min)
    };
    Some(P50P99 {
        p50: s(|p| p.p50),
        p99: s(|p| p.p99),
    })
}

/// One side of an A/B: its configuration, whether it has the feature, and
/// the name of its runs' directories.
pub struct Side<'a> {
    pub cfg: &'a LaunchConfig,
    pub with: bool,
    pub dir_name: &'a str,
}

/// The e2e figure an A/B compares, of a run's directory and report.
pub type Figure<'a> = &'a dyn Fn(&Path, &Report) -> Option<Summary>;

/// A run of `side` in `round`, made into `dir`.
pub fn ab_run(
    round: u32,
    side: &Side,
    (out, dir): (&Path, &Path),
    report: &Report,
    figure: Figure,
) -> AbRun {
    AbRun {
        round,
        with: side.with,
        dir: relative(out, dir),
        e2e_us: figure(dir, report).map(P50P99::from),
        deadline_misses: report.deadline_misses,
    }
}

/// Rounds `2..=rounds` of `main` and `other` (module docs for the order),
/// each run by `run(cfg, dir)` into `out/NAME-rR`.
pub fn further_rounds(
    (main, other): (&Side, &Side),
    rounds: u32,
    out: &Path,
    figure: Figure,
    mut run: impl FnMut(&LaunchConfig, &Path) -> anyhow::Result<Report>,
) -> anyhow::Result<Vec<AbRun>> {
    let mut runs = Vec::new();
    for round in 2..=rounds {
        let order = if round % 2 == 0 {
            [other, main]
        } else {
            [main, other]
        };
        for side in order {
            let dir: PathBuf = out.join(format!("{}-r{round}", side.dir_name));
            eprintln!(
                "bench, A/B round {round} of {rounds}: the stack {} ({})",
                if side.with { "with" } else { "without" },
                dir.display()
            );
            let report = run(side.cfg, &dir)?;
            runs.push(ab_run(round, side, (out, &dir), &report, figure));
        }
    }
    Ok(runs)
}

fn relative(out: &Path, dir: &Path) -> String {
    dir.strip_prefix(out).unwrap_or(dir).display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(round: u32, with: bool, p50: f64, p99: f64) -> AbRun {
        AbRun {
            round,
            with,
            dir: String::new(),
            e2e_us: Some(P50P99 { p50, p99 }),
            deadline_misses: 0,
        }
    }

    #[test]
    fn the_cost_is_the_difference_of_medians_set_against_the_larger_spread() {
        let r = AbRounds::of(
            3,
            vec![
                run(1, false, 100.0, 200.0),
                run(1, true, 104.0, 260.0),
                run(2, true, 98.0, 250.0),
                run(2, false, 110.0, 205.0),
                run(3, false, 105.0, 210.0),
                run(3, true, 101.0, 255.0),
            ],
        );
        let c = r.cost_us.unwrap();
        // medians: without 105 / 205, with 101 / 255
        assert_eq!((c.p50, c.p99), (-4.0, 50.0));
        // spreads: without 10 / 10, with 6 / 10
        let n = r.noise_us.unwrap();
        assert_eq!((n.p50, n.p99), (10.0, 10.0));
        assert_eq!(r.within_noise_p50, Some(true));
        assert_eq!(r.within_noise_p99, Some(false));
    }

    #[test]
    fn one_round_has_no_noise_figure_and_an_even_count_takes_the_middle_two() {
        let one = AbRounds::of(
            1,
            vec![run(1, false, 100.0, 200.0), run(1, true, 90.0, 150.0)],
        );
        assert_eq!(one.cost_us.map(|c| c.p50), Some(-10.0));
        assert!(one.noise_us.is_none() && one.within_noise_p50.is_none());
        let m = median(&[P50P99 { p50: 1.0, p99: 4.0 }, P50P99 { p50: 3.0, p99: 2.0 }]).unwrap();
        assert_eq!((m.p50, m.p99), (2.0, 3.0));
        assert!(median(&[]).is_none());
    }

    #[test]
    fn a_run_without_figures_is_left_out() {
        let mut runs = vec![run(1, false, 100.0, 200.0), run(1, true, 90.0, 150.0)];
        runs.push(AbRun {
            e2e_us: None,
            ..run(2, true, 0.0, 0.0)
        });
        runs.push(run(2, false, 104.0, 204.0));
        let r = AbRounds::of(2, runs);
        // one run with figures with the feature: the noise is the spread
        // of the runs without it
        assert_eq!(r.noise_us.map(|n| n.p50), Some(4.0));
        assert_eq!(r.median_without_us.map(|m| m.p50), Some(102.0));
        assert_eq!(r.cost_us.map(|c| c.p50), Some(-12.0));
    }
}

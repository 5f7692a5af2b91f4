//! Stage timing with HdrHistograms.
//!
//! Every process records, in nanoseconds: input age on receipt
//! (`now - origin_ns`), compute time, output age on publish, and the
//! inter-arrival period of its input; more named histograms can be added at
//! set-up (sim-hardware's tick jitter, the end-to-end latency). At the end
//! of a run [`StageTimers::write_histograms`] writes each as a standard
//! `.hgrm` percentile table in microseconds, and one JSON summary.
//!
//! Histograms cover 1 ns .. 10 s with 3 significant digits, allocated at
//! set-up; recording saturates at the range and never allocates.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Lowest recordable value (ns).
pub const LOWEST_NS: u64 = 1;
/// Highest recordable value (ns): 10 s. Larger values are clamped to it.
pub const HIGHEST_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept.
pub const SIGFIG: u8 = 3;
/// ns per reported unit (µs).
const NS_PER_US: f64 = 1_000.0;

/// Errors of histogram creation and output.
#[derive(Debug, thiserror::Error)]
pub enum TimingError {
    /// A histogram could not be created (never, with the fixed bounds).
    #[error("cannot create histogram {name:?}: {reason}")]
    Create {
        /// Histogram name.
        name: &'static str,
        /// hdrhistogram's reason.
        reason: String,
    },
    /// Two histograms with the same name.
    #[error("histogram {0:?} exists already")]
    Duplicate(&'static str),
    /// Writing a file failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// JSON serialization failed.
    #[error("cannot serialize the summary: {0}")]
    Json(#[from] serde_json::Error),
}

/// Handle of one histogram of a [`StageTimers`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HistId(usize);

/// The summary of one histogram, in µs (`count` is a number of samples).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Summary {
    /// Values recorded.
    pub count: u64,
    /// Median (µs).
    pub p50: f64,
    /// 99th percentile (µs).
    pub p99: f64,
    /// 99.9th percentile (µs).
    pub p999: f64,
    /// 99.99th percentile (µs).
    pub p9999: f64,
    /// Maximum (µs).
    pub max: f64,
    /// Mean (µs).
    pub mean: f64,
}

/// A set of named histograms, four standard ones first.
#[derive(Debug, Clone)]
pub struct StageTimers {
    hists: Vec<(&'static str, Histogram<u64>)>,
    last_arrival_ns: Option<u64>,
}

impl StageTimers {
    /// Input age on receipt: `now - origin_ns`.
    pub const INPUT_AGE: HistId = HistId(0);
    /// Compute time of one cycle.
    pub const COMPUTE: HistId = HistId(1);
    /// Output age on publish: `stamp_ns - origin_ns`.
    pub const OUTPUT_AGE: HistId = HistId(2);
    /// Inter-arrival period of the input.
    pub const PERIOD: HistId = HistId(3);

    /// The four standard histograms ("input_age", "compute", "output_age",
    /// "period").
    pub fn new() -> Result<Self, TimingError> {
        let mut t = StageTimers {
            hists: Vec::with_capacity(8),
            last_arrival_ns: None,
        };
        for name in ["input_age", "compute", "output_age", "period"] {
            t.add(name)?;
        }
        Ok(t)
    }

    /// Adds a histogram `name` (e.g. "tick_jitter", "e2e_latency"); set-up only.
    pub fn add(&mut self, name: &'static str) -> Result<HistId, TimingError> {
        if self.hists.iter().any(|(n, _)| *n == name) {
            return Err(TimingError::Duplicate(name));
        }
        let h = Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG).map_err(|e| {
            TimingError::Create {
                name,
                reason: format!("{e:?}"),
            }
        })?;
        self.hists.push((name, h));
        Ok(HistId(self.hists.len() - 1))
    }

    /// Records `ns` in histogram `id`, clamped to the range. Never allocates.
    #[inline]
    pub fn record(&mut self, id: HistId, ns: u64) {
        if let Some((_, h)) = self.hists.get_mut(id.0) {
            h.saturating_record(ns.clamp(LOWEST_NS, HIGHEST_NS));
        }
    }

    /// Records the period since the previous arrival (nothing on the first).
    #[inline]
    pub fn record_arrival(&mut self, now_ns: u64) {
        // One arrival is one cycle of the process: the allocation counter's
        // warm-up clock (see `alloc_count`).
        crate::alloc_count::note_cycle();
        if let Some(prev) = self.last_arrival_ns {
            self.record(Self::PERIOD, now_ns.saturating_sub(prev));
        }
        self.last_arrival_ns = Some(now_ns);
    }

    /// The histogram `id`, if it exists.
    pub fn histogram(&self, id: HistId) -> Option<&Histogram<u64>> {
        self.hists.get(id.0).map(|(_, h)| h)
    }

    /// The histogram named `name`, if it exists.
    pub fn by_name(&self, name: &str) -> Option<&Histogram<u64>> {
        self.hists.iter().find(|(n, _)| *n == name).map(|(_, h)| h)
    }

    /// Percentile `q` (0..=1) of histogram `id` in ns (0 if empty). Scans
    /// the histogram: for housekeeping, not for every cycle.
    pub fn value_at_quantile_ns(&self, id: HistId, q: f64) -> u64 {
        self.histogram(id)
            .map(|h| {
                if h.is_empty() {
                    0
                } else {
                    h.value_at_quantile(q)
                }
            })
            .unwrap_or(0)
    }

    /// Maximum of histogram `id` in ns (0 if empty).
    pub fn max_ns(&self, id: HistId) -> u64 {
        self.histogram(id)
            .map(|h| if h.is_empty() { 0 } else { h.max() })
            .unwrap_or(0)
    }

    /// The µs summary of histogram `id`.
    pub fn summary(&self, id: HistId) -> Summary {
        self.histogram(id).map(summarize).unwrap_or_default()
    }

    /// Names and summaries of all histograms.
    pub fn summaries(&self) -> Vec<(&'static str, Summary)> {
        self.hists.iter().map(|(n, h)| (*n, summarize(h))).collect()
    }

    /// Clears every histogram (keeps their memory).
    pub fn reset(&mut self) {
        for (_, h) in &mut self.hists {
            h.reset();
        }
        self.last_arrival_ns = None;
    }

    /// Writes `DIR/PROCESS.HIST.hgrm` for every histogram (HdrHistogram
    /// percentile distribution, values in µs) and `DIR/PROCESS.hist.json`
    /// with `{hist: {count, p50, p99, p999, p9999, max, mean}}` in µs.
    /// Creates `dir` if needed. Returns the files written.
    pub fn write_histograms(
        &self,
        dir: &Path,
        process_name: &str,
    ) -> Result<Vec<PathBuf>, TimingError> {
        std::fs::create_dir_all(dir).map_err(|source| TimingError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut written = Vec::with_capacity(self.hists.len() + 1);
        let mut summary = serde_json::Map::new();
        for (name, h) in &self.hists {
            let path = dir.join(format!("{process_name}.{name}.hgrm"));
            std::fs::write(&path, percentile_text(h)).map_err(|source| TimingError::Io {
                path: path.clone(),
                source,
            })?;
            written.push(path);
            summary.insert((*name).to_string(), serde_json::to_value(summarize(h))?);
        }
        let path = dir.join(format!("{process_name}.hist.json"));
        let json = serde_json::to_string_pretty(&serde_json::Value::Object(summary))?;
        std::fs::write(&path, json).map_err(|source| TimingError::Io {
            path: path.clone(),
            source,
        })?;
        written.push(path);
        Ok(written)
    }
}

fn summarize(h: &Histogram<u64>) -> Summary {
    if h.is_empty() {
        return Summary::default();
    }
    let us = |ns: u64| ns as f64 / NS_PER_US;
    Summary {
        count: h.len(),
        p50: us(h.value_at_quantile(0.50)),
        p99: us(h.value_at_quantile(0.99)),
        p999: us(h.value_at_quantile(0.999)),
        p9999: us(h.value_at_quantile(0.9999)),
        max: us(h.max()),
        mean: h.mean() / NS_PER_US,
    }
}

/// The HdrHistogram percentile distribution of `h` (values in µs), as
/// `HistogramLogProcessor` / `outputPercentileDistribution` print it, with
/// 5 reporting ticks per half distance: readable by the usual `.hgrm`
/// plotters.
pub fn percentile_text(h: &Histogram<u64>) -> String {
    let mut out = String::with_capacity(8 * 1024);
    let _ = writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    let mut total: u64 = 0;
    if !h.is_empty() {
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / NS_PER_US;
            let q = v.quantile_iterated_to();
            if q < 1.0 {
                let _ = writeln!(
                    out,
                    "{value:12.3} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(out, "{value:12.3} {q:2.12} {total:10}");
            }
        }
    }
    let (mean, stdev, max) = if h.is_empty() {
        (0.0, 0.0, 0.0)
    } else {
        (
            h.mean() / NS_PER_US,
            h.stdev() / NS_PER_US,
            h.max() as f64 / NS_PER_US,
        )
    };
    let sub_buckets = (2.0 * 10f64.powi(i32::from(h.sigfig())))
        .log2()
        .ceil()
        .exp2() as u64;
    let _ = writeln!(
        out,
        "#[Mean    = {mean:12.3}, StdDeviation   = {stdev:12.3}]"
    );
    let _ = writeln!(
        out,
        "#[Max     = {max:12.3}, Total count    = {:12}]",
        h.len()
    );
    let _ = writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {sub_buckets:12}]",
        h.buckets()
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_and_summarize() {
        let mut t = StageTimers::new().expect("timers");
        let jitter = t.add("tick_jitter").expect("add");
        assert!(t.add("tick_jitter").is_err());
        for i in 1..=1000u64 {
            t.record(StageTimers::COMPUTE, i * 1_000); // 1..1000 µs
            t.record(jitter, 0); // clamps to 1 ns
        }
        t.record(StageTimers::COMPUTE, u64::MAX); // saturates at 10 s
        t.record_arrival(1_000);
        t.record_arrival(1_000_000);
        let s = t.summary(StageTimers::COMPUTE);
        assert_eq!(s.count, 1001);
        assert!((s.p50 - 500.0).abs() < 2.0, "{s:?}"); // 3 significant digits
        assert!((s.max - 10_000_000.0).abs() / 10_000_000.0 < 1e-3, "{s:?}");
        assert_eq!(t.summary(StageTimers::PERIOD).count, 1);
        assert_eq!(t.summary(StageTimers::INPUT_AGE), Summary::default());
        assert_eq!(t.summary(jitter).count, 1000);
    }
}

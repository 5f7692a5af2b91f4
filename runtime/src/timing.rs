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
//! set-up; recording saturates at the range and never allocates. A record
//! on the cycle's path only notes the value; the histograms take the noted
//! values in the process's housekeeping ([`StageTimers::flush`]), where
//! their cache misses cost the chain nothing, and before every figure is
//! read.
//!
//! Beside the cumulative histograms, input age and compute time are also
//! recorded into a second, *interval* histogram each: the stats publisher
//! closes the interval about once a second ([`StageTimers::close_interval`],
//! on its 10 Hz tick, never per cycle), keeps its percentiles as the last
//! completed interval's ([`IntervalFigures`], the `*_1s_ns` figures of
//! `diag/stats`) and resets it. Closing scans and clears two histograms:
//! no allocation.

use std::cell::RefCell;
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
/// The length of an interval of [`IntervalFigures`] (ns): one second.
pub const INTERVAL_NS: u64 = 1_000_000_000;
/// How much earlier than [`INTERVAL_NS`] a close may come and still end the
/// interval: the 10 Hz tick that closes it jitters around its schedule, and
/// an interval is closed by the tick nearest to one second, not the one
/// after it.
pub const INTERVAL_SLACK_NS: u64 = 50_000_000;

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

/// The percentiles of the last completed interval (ns; 0 where the
/// interval held no value, and before the first interval completed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct IntervalFigures {
    /// Median compute time.
    pub compute_p50_ns: u64,
    /// 99th percentile of the compute time.
    pub compute_p99_ns: u64,
    /// 99th percentile of the input age on receipt.
    pub input_age_p99_ns: u64,
    /// Compute times recorded in the interval.
    pub compute_count: u64,
    /// Input ages recorded in the interval.
    pub input_age_count: u64,
    /// The interval's length (ns).
    pub length_ns: u64,
}

/// The interval histograms of input age and compute time.
#[derive(Debug, Clone)]
struct Interval {
    input_age: Histogram<u64>,
    compute: Histogram<u64>,
    /// When the present interval opened (the first close call opens the
    /// first one; what was recorded before belongs to it).
    opened_ns: Option<u64>,
    last: IntervalFigures,
}

impl Interval {
    fn new() -> Result<Self, TimingError> {
        Ok(Interval {
            input_age: new_histogram("input_age (interval)")?,
            compute: new_histogram("compute (interval)")?,
            opened_ns: None,
            last: IntervalFigures::default(),
        })
    }

    /// The interval histogram of `id`, if it has one.
    #[inline]
    fn hist_mut(&mut self, id: HistId) -> Option<&mut Histogram<u64>> {
        match id {
            StageTimers::INPUT_AGE => Some(&mut self.input_age),
            StageTimers::COMPUTE => Some(&mut self.compute),
            _ => None,
        }
    }

    /// Closes the interval if it is due at `now_ns` (see
    /// [`StageTimers::close_interval`]).
    fn close(&mut self, now_ns: u64) -> bool {
        let Some(opened) = self.opened_ns else {
            self.opened_ns = Some(now_ns);
            return false;
        };
        let length_ns = now_ns.saturating_sub(opened);
        if length_ns < INTERVAL_NS - INTERVAL_SLACK_NS {
            return false;
        }
        self.last = IntervalFigures {
            compute_p50_ns: quantile_ns(&self.compute, 0.50),
            compute_p99_ns: quantile_ns(&self.compute, 0.99),
            input_age_p99_ns: quantile_ns(&self.input_age, 0.99),
            compute_count: self.compute.len(),
            input_age_count: self.input_age.len(),
            length_ns,
        };
        self.compute.reset();
        self.input_age.reset();
        self.opened_ns = Some(now_ns);
        true
    }

    fn reset(&mut self) {
        self.compute.reset();
        self.input_age.reset();
        self.opened_ns = None;
        self.last = IntervalFigures::default();
    }
}

/// A histogram of the fixed bounds, named `name` in the error.
fn new_histogram(name: &'static str) -> Result<Histogram<u64>, TimingError> {
    Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG).map_err(|e| TimingError::Create {
        name,
        reason: format!("{e:?}"),
    })
}

/// Quantile `q` of `h` in ns, 0 if empty.
fn quantile_ns(h: &Histogram<u64>, q: f64) -> u64 {
    if h.is_empty() {
        0
    } else {
        h.value_at_quantile(q)
    }
}

/// Values a [`StageTimers`] keeps before it records them: a few periods of
/// a stage's records (4 a cycle), more than one 10 Hz stats tick's.
pub const PENDING: usize = 1024;

/// The bits of a pending entry that hold the value (the rest: the
/// histogram's index). [`HIGHEST_NS`] needs 34.
const VALUE_BITS: u32 = 48;

/// The histograms and the values not yet recorded in them.
#[derive(Debug, Clone)]
struct Recorded {
    hists: Vec<(&'static str, Histogram<u64>)>,
    interval: Interval,
    /// `id << VALUE_BITS | ns`, in the order recorded.
    pending: Box<[u64]>,
    pending_len: usize,
}

impl Recorded {
    /// Records `ns` (clamped) in histogram `id` now, and in its interval
    /// histogram if it has one.
    fn record_now(&mut self, id: HistId, ns: u64) {
        let ns = ns.clamp(LOWEST_NS, HIGHEST_NS);
        if let Some((_, h)) = self.hists.get_mut(id.0) {
            h.saturating_record(ns);
        }
        if let Some(h) = self.interval.hist_mut(id) {
            h.saturating_record(ns);
        }
    }

    /// Records every pending value, in order.
    fn flush(&mut self) {
        let n = std::mem::take(&mut self.pending_len);
        for i in 0..n {
            let e = self.pending[i];
            let id = HistId((e >> VALUE_BITS) as usize);
            self.record_now(id, e & ((1 << VALUE_BITS) - 1));
        }
    }

    fn histogram(&self, id: HistId) -> Option<&Histogram<u64>> {
        self.hists.get(id.0).map(|(_, h)| h)
    }
}

/// A set of named histograms, four standard ones first, and the interval
/// histograms of input age and compute time.
///
/// [`Self::record`] only notes the value (one store); the histograms take
/// it at the next [`Self::flush`], or when a reader needs them: every
/// figure, [`Self::close_interval`] and [`Self::write_histograms`] flush
/// first. A histogram's record touches its own cache lines in 200 kB of
/// counts, which a stage's caches have lost by its next cycle: between
/// its publish and its wait for the next input that cost is on the chain's
/// latency, in the 10 Hz housekeeping it is not.
#[derive(Debug, Clone)]
pub struct StageTimers {
    last_arrival_ns: Option<u64>,
    /// Interior: recording reaches it through `&mut self` (`get_mut`, no
    /// run-time check); the readers, which the stats publisher is handed
    /// shared, flush through `&self` (`try_borrow_mut`, never contended:
    /// the borrows are local to this type's methods).
    inner: RefCell<Recorded>,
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
            last_arrival_ns: None,
            inner: RefCell::new(Recorded {
                hists: Vec::with_capacity(8),
                interval: Interval::new()?,
                pending: vec![0; PENDING].into_boxed_slice(),
                pending_len: 0,
            }),
        };
        for name in ["input_age", "compute", "output_age", "period"] {
            t.add(name)?;
        }
        Ok(t)
    }

    /// Adds a histogram `name` (e.g. "tick_jitter", "e2e_latency"); set-up only.
    pub fn add(&mut self, name: &'static str) -> Result<HistId, TimingError> {
        let r = self.inner.get_mut();
        if r.hists.iter().any(|(n, _)| *n == name) {
            return Err(TimingError::Duplicate(name));
        }
        let h = new_histogram(name)?;
        r.hists.push((name, h));
        Ok(HistId(r.hists.len() - 1))
    }

    /// Records `ns` in histogram `id`, clamped to the range (input age and
    /// compute time also in their interval histogram): noted now, in the
    /// histograms at the next flush (at once when [`PENDING`] values wait).
    /// Never allocates.
    #[inline]
    pub fn record(&mut self, id: HistId, ns: u64) {
        let r = self.inner.get_mut();
        if r.pending_len == r.pending.len() {
            r.flush();
        }
        let ns = ns.min(HIGHEST_NS);
        r.pending[r.pending_len] = (id.0 as u64) << VALUE_BITS | ns;
        r.pending_len += 1;
    }

    /// Records the pending values in the histograms: for the 10 Hz
    /// housekeeping, off the chain's latency. Never allocates.
    pub fn flush(&mut self) {
        self.inner.get_mut().flush();
    }

    /// Values noted and not yet in the histograms.
    pub fn pending(&self) -> usize {
        self.inner.try_borrow().map_or(0, |r| r.pending_len)
    }

    /// Closes the present interval of input age and compute time if it has
    /// lasted about [`INTERVAL_NS`] at `now_ns` (at least `INTERVAL_NS -
    /// INTERVAL_SLACK_NS`): its percentiles become
    /// [`Self::last_interval`] and its histograms are reset. The pending
    /// values go in first (they were recorded before `now_ns`). The first
    /// call opens the first interval. Returns whether it closed one. Scans
    /// and clears two histograms (tens of µs): for the 10 Hz stats tick,
    /// not for every cycle. Never allocates.
    pub fn close_interval(&self, now_ns: u64) -> bool {
        self.inner.try_borrow_mut().is_ok_and(|mut r| {
            r.flush();
            r.interval.close(now_ns)
        })
    }

    /// The figures of the last completed interval ([`Self::close_interval`]).
    pub fn last_interval(&self) -> IntervalFigures {
        self.inner
            .try_borrow()
            .map(|r| r.interval.last)
            .unwrap_or_default()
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

    /// `f` of histogram `id` (flushed), or `default` if it does not exist.
    fn with_histogram<R>(&self, id: HistId, default: R, f: impl FnOnce(&Histogram<u64>) -> R) -> R {
        match self.inner.try_borrow_mut() {
            Ok(mut r) => {
                r.flush();
                r.histogram(id).map_or(default, f)
            }
            Err(_) => default,
        }
    }

    /// Percentile `q` (0..=1) of histogram `id` in ns (0 if empty). Scans
    /// the histogram: for housekeeping, not for every cycle.
    pub fn value_at_quantile_ns(&self, id: HistId, q: f64) -> u64 {
        self.with_histogram(id, 0, |h| quantile_ns(h, q))
    }

    /// Maximum of histogram `id` in ns (0 if empty).
    pub fn max_ns(&self, id: HistId) -> u64 {
        self.with_histogram(id, 0, |h| if h.is_empty() { 0 } else { h.max() })
    }

    /// The µs summary of histogram `id`.
    pub fn summary(&self, id: HistId) -> Summary {
        self.with_histogram(id, Summary::default(), summarize)
    }

    /// Names and summaries of all histograms.
    pub fn summaries(&self) -> Vec<(&'static str, Summary)> {
        match self.inner.try_borrow_mut() {
            Ok(mut r) => {
                r.flush();
                r.hists.iter().map(|(n, h)| (*n, summarize(h))).collect()
            }
            Err(_) => Vec::new(),
        }
    }

    /// Clears every histogram, the interval ones too, and the pending
    /// values (keeps their memory).
    pub fn reset(&mut self) {
        let r = self.inner.get_mut();
        for (_, h) in &mut r.hists {
            h.reset();
        }
        r.pending_len = 0;
        r.interval.reset();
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
        let mut r = self.inner.borrow_mut();
        r.flush();
        let mut written = Vec::with_capacity(r.hists.len() + 1);
        let mut summary = serde_json::Map::new();
        for (name, h) in &r.hists {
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

    #[test]
    fn noted_values_reach_the_histograms_at_a_flush_or_a_read() {
        let mut t = StageTimers::new().expect("timers");
        let extra = t.add("extra").expect("add");
        t.record(StageTimers::COMPUTE, 3_000);
        t.record(extra, u64::MAX);
        assert_eq!(t.pending(), 2);
        t.flush();
        assert_eq!(t.pending(), 0);
        assert_eq!(t.summary(StageTimers::COMPUTE).count, 1);
        assert!((t.summary(extra).max - 10_000_000.0).abs() < 1e4); // clamped
                                                                    // A read flushes first.
        t.record(StageTimers::COMPUTE, 4_000);
        let top = t.value_at_quantile_ns(StageTimers::COMPUTE, 1.0);
        assert!((3_996..=4_004).contains(&top), "{top}"); // 3 significant digits
        assert_eq!(t.pending(), 0);
        // A full note flushes itself: nothing is lost, every value keeps
        // its histogram.
        let n = 3 * PENDING as u64 + 7;
        for i in 1..=n {
            t.record(StageTimers::OUTPUT_AGE, i);
            t.record(extra, 1);
        }
        assert!(t.pending() <= PENDING);
        assert_eq!(t.summary(StageTimers::OUTPUT_AGE).count, n);
        let max = t.summary(StageTimers::OUTPUT_AGE).max;
        assert!((max - n as f64 / 1e3).abs() < 1e-2, "{max}");
        assert_eq!(t.summary(extra).count, n + 1);
        assert_eq!(t.summary(StageTimers::COMPUTE).count, 2);
        // reset() drops what is noted too.
        t.record(StageTimers::COMPUTE, 1);
        t.reset();
        assert_eq!(t.summary(StageTimers::COMPUTE).count, 0);
    }

    #[test]
    fn interval_figures_cover_the_last_second_only() {
        let s = 1_000_000_000u64;
        let mut t = StageTimers::new().expect("timers");
        assert_eq!(t.last_interval(), IntervalFigures::default());
        // Before the first close: belongs to the first interval.
        t.record(StageTimers::COMPUTE, 5_000);
        assert!(!t.close_interval(10 * s)); // opens it
        for i in 1..=100u64 {
            t.record(StageTimers::COMPUTE, i * 1_000); // 1..100 µs
            t.record(StageTimers::INPUT_AGE, 50_000);
            t.record(StageTimers::OUTPUT_AGE, 7); // no interval histogram
        }
        assert!(!t.close_interval(10 * s + s / 2)); // too early
        assert_eq!(t.last_interval(), IntervalFigures::default());
        // A tick a little early still closes it.
        assert!(t.close_interval(11 * s - INTERVAL_SLACK_NS));
        let f = t.last_interval();
        assert_eq!(f.compute_count, 101);
        assert_eq!(f.input_age_count, 100);
        assert_eq!(f.length_ns, s - INTERVAL_SLACK_NS);
        assert!((49_900..=50_100).contains(&f.compute_p50_ns), "{f:?}");
        assert!((98_900..=99_100).contains(&f.compute_p99_ns), "{f:?}");
        assert!((49_900..=50_100).contains(&f.input_age_p99_ns), "{f:?}");
        // The next interval starts empty; the cumulative ones keep all.
        for _ in 0..10 {
            t.record(StageTimers::COMPUTE, 2_000_000);
        }
        assert!(!t.close_interval(11 * s));
        assert!(t.close_interval(12 * s));
        let g = t.last_interval();
        assert_eq!((g.compute_count, g.input_age_count), (10, 0));
        assert!((1_999_000..=2_001_000).contains(&g.compute_p50_ns), "{g:?}");
        assert_eq!(g.input_age_p99_ns, 0);
        assert_eq!(t.summary(StageTimers::COMPUTE).count, 111);
        // An empty interval: zeros.
        assert!(t.close_interval(13 * s));
        assert_eq!(t.last_interval().compute_p99_ns, 0);
        // reset() forgets the interval too.
        t.record(StageTimers::COMPUTE, 1_000);
        t.reset();
        assert_eq!(t.last_interval(), IntervalFigures::default());
        assert!(!t.close_interval(20 * s));
    }
}

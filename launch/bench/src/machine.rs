//! Facts about the machine, and the memory of the stack's processes sampled
//! while it runs.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use launch_report::report;

use serde::Serialize;

/// Memory sampling interval.
pub const SAMPLE_EVERY: Duration = Duration::from_millis(100);

pub use runtime::machine::{machine, Machine};

/// Memory of one process of the stack.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ProcMemory {
    /// Peak resident set (VmHWM) last seen while it ran (KiB).
    pub peak_rss_kib: u64,
    /// Mean VmRSS over the first 10 % of the samples (KiB).
    pub rss_first_10pct_kib: f64,
    /// Mean VmRSS over the last 10 % of the samples (KiB).
    pub rss_last_10pct_kib: f64,
    /// last - first (KiB): 0 when memory does not grow.
    pub rss_growth_kib: f64,
    /// Samples taken.
    pub samples: usize,
}

/// Memory of the stack run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Memory {
    /// Per process.
    pub processes: BTreeMap<String, ProcMemory>,
    /// Largest total size of the run's `/dev/shm` files seen (bytes).
    pub shm_total_bytes_max: u64,
    /// Number of those files at that moment.
    pub shm_files: usize,
    /// RSS over time: `[t_s, rss_kib]` per process (every [`SAMPLE_EVERY`]).
    pub rss_over_time_kib: BTreeMap<String, Vec<(f64, u64)>>,
}

fn status_kib(text: &str, key: &str) -> Option<u64> {
    text.lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}

/// Samples the stack run in `dir` until `stop`: RSS of every process that
/// wrote a fresh `.ready`, and the `/dev/shm` files of `shm_stem`.
pub fn sample_memory(
    dir: PathBuf,
    shm_stem: String,
    since: SystemTime,
    stop: Arc<AtomicBool>,
) -> Memory {
    let mut m = Memory::default();
    let t0 = Instant::now();
    let names = report::all_processes();
    while !stop.load(Ordering::Relaxed) {
        let t = t0.elapsed().as_secs_f64();
        for name in &names {
            let ready = dir.join(format!("{name}.ready"));
            let fresh = std::fs::metadata(&ready)
                .and_then(|md| md.modified())
                .is_ok_and(|mt| mt >= since);
            if !fresh {
                continue;
            }
            let Some(pid) = std::fs::read_to_string(&ready)
                .ok()
                .and_then(|s| s.trim().parse::<u32>().ok())
            else {
                continue;
            };
            let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
                continue;
            };
            let (Some(rss), hwm) = (status_kib(&status, "VmRSS:"), status_kib(&status, "VmHWM:"))
            else {
                continue;
            };
            let e = m.processes.entry(name.to_string()).or_default();
            e.peak_rss_kib = e.peak_rss_kib.max(hwm.unwrap_or(rss));
            m.rss_over_time_kib
                .entry(name.to_string())
                .or_default()
                .push((t, rss));
        }
        let (mut total, mut n) = (0u64, 0usize);
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&shm_stem) {
                    total += e.metadata().map(|md| md.len()).unwrap_or(0);
                    n += 1;
                }
            }
        }
        if total > m.shm_total_bytes_max {
            m.shm_total_bytes_max = total;
            m.shm_files = n;
        }
        std::thread::sleep(SAMPLE_EVERY);
    }
    for (name, series) in &m.rss_over_time_kib {
        let n = series.len();
        let k = (n / 10).max(1);
        let mean =
            |s: &[(f64, u64)]| s.iter().map(|x| x.1 as f64).sum::<f64>() / s.len().max(1) as f64;
        if let Some(e) = m.processes.get_mut(name) {
            e.samples = n;
            e.rss_first_10pct_kib = mean(&series[..k.min(n)]);
            e.rss_last_10pct_kib = mean(&series[n.saturating_sub(k)..]);
            e.rss_growth_kib = e.rss_last_10pct_kib - e.rss_first_10pct_kib;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_lines_parse() {
        let t = "Name:\tx\nVmHWM:\t  1234 kB\nVmRSS:\t  1000 kB\n";
        assert_eq!(status_kib(t, "VmHWM:"), Some(1234));
        assert_eq!(status_kib(t, "VmRSS:"), Some(1000));
        assert_eq!(status_kib(t, "VmSwap:"), None);
    }
}

//! `RUN_DIR/intervals.jsonl`: the run's figures per interval, beside the
//! whole-run histograms the processes write at the end. Every
//! `run.stats_interval_s` (and once at the end) one line: per process the
//! cycles, deadline misses and lost samples of the interval, its compute
//! p50/p99 and input-age p99 over its last second (`diag/stats`), and the
//! totals so far. A run until stopped thus shows how it did hour by hour;
//! one line per minute is about 2 MB a day.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use shared_types::topology;
use shared_types::Stats;

/// The writer of `intervals.jsonl`.
pub struct Intervals {
    path: PathBuf,
    every_ns: u64,
    start_ns: u64,
    next_ns: u64,
    /// The newest stats sample per process code.
    last: BTreeMap<u32, Stats>,
    /// The one of the previous line.
    prev: BTreeMap<u32, Stats>,
    lines: u64,
}

impl Intervals {
    /// Lines every `every_s` from `now_ns`, into `dir/intervals.jsonl`.
    pub fn new(dir: &Path, every_s: f64, now_ns: u64) -> Self {
        let every_ns = (every_s * 1e9) as u64;
        Intervals {
            path: dir.join("intervals.jsonl"),
            every_ns,
            start_ns: now_ns,
            next_ns: now_ns + every_ns,
            last: BTreeMap::new(),
            prev: BTreeMap::new(),
            lines: 0,
        }
    }

    /// The newest `diag/stats` sample of a process (of its running instance).
    pub fn observe(&mut self, s: &Stats) {
        self.last.insert(s.process, *s);
    }

    /// Writes the line of the interval that ended, if one did by `now_ns`.
    pub fn tick(&mut self, now_ns: u64) {
        if now_ns >= self.next_ns {
            self.write(now_ns);
            self.next_ns = now_ns + self.every_ns;
        }
    }

    /// The last (partial) interval, at the end of the run.
    pub fn finish(&mut self, now_ns: u64) {
        self.write(now_ns);
    }

    /// Lines written.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// The line for the interval ending at `now_ns`.
    pub fn line(&self, now_ns: u64) -> serde_json::Value {
        let us = |ns: u64| (ns > 0).then_some(ns as f64 / 1e3);
        let mut procs = serde_json::Map::new();
        for (code, s) in &self.last {
            let Some(spec) = topology::by_code(*code) else {
                continue;
            };
            // a restarted process counts again from 0
            let p = self.prev.get(code).filter(|p| p.pid == s.pid);
            let d = |f: fn(&Stats) -> u64| s_delta(f(s), p.map(f));
            procs.insert(
                spec.name.to_string(),
                serde_json::json!({
                    "pid": s.pid,
                    "cycles": d(|x| x.cycles),
                    "deadline_misses": d(|x| x.deadline_misses),
                    "lost": d(|x| x.lost),
                    "rejected": d(|x| x.rejected),
                    "compute_p50_1s_us": us(s.compute_p50_1s_ns),
                    "compute_p99_1s_us": us(s.compute_p99_1s_ns),
                    "input_age_p99_1s_us": us(s.input_age_p99_1s_ns),
                    "total_cycles": s.cycles,
                    "total_deadline_misses": s.deadline_misses,
                    "total_lost": s.lost,
                    "compute_p99_us": us(s.compute_p99_ns),
                }),
            );
        }
        serde_json::json!({
            "t_s": now_ns.saturating_sub(self.start_ns) as f64 / 1e9,
            "processes": procs,
        })
    }

    fn write(&mut self, now_ns: u64) {
        if self.last.is_empty() {
            return;
        }
        let line = self.line(now_ns);
        let ok = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.path)
            .and_then(|mut f| writeln!(f, "{line}"));
        match ok {
            Ok(()) => self.lines += 1,
            Err(e) => tracing::warn!("cannot write {}: {e}", self.path.display()),
        }
        self.prev = self.last.clone();
    }
}

/// `now − before` (all of `now` without a before).
fn s_delta(now: u64, before: Option<u64>) -> u64 {
    now.saturating_sub(before.unwrap_or(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(process: u32, pid: u32, cycles: u64, misses: u64) -> Stats {
        Stats {
            process,
            pid,
            cycles,
            deadline_misses: misses,
            compute_p50_1s_ns: 5_000,
            ..Stats::default()
        }
    }

    #[test]
    fn each_line_has_the_interval_of_each_process_and_a_restart_counts_anew() {
        let dir = std::env::temp_dir().join(format!("sw-iv-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut iv = Intervals::new(&dir, 1.0, 0);
        iv.observe(&stats(4, 100, 1000, 2));
        iv.tick(500_000_000);
        assert_eq!(iv.lines(), 0, "not yet a second");
        iv.tick(1_000_000_000);
        iv.observe(&stats(4, 100, 2000, 5));
        iv.tick(2_000_000_000);
        // the controller restarted: its counters start again
        iv.observe(&stats(4, 200, 300, 0));
        iv.finish(2_500_000_000);
        let text = std::fs::read_to_string(dir.join("intervals.jsonl")).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 3);
        let c = |k: usize, f: &str| lines[k]["processes"]["controller"][f].as_u64().unwrap();
        assert_eq!((c(0, "cycles"), c(0, "deadline_misses")), (1000, 2));
        assert_eq!((c(1, "cycles"), c(1, "deadline_misses")), (1000, 3));
        assert_eq!((c(2, "cycles"), c(2, "total_cycles")), (300, 300));
        assert_eq!(
            lines[1]["processes"]["controller"]["compute_p50_1s_us"],
            5.0
        );
        assert_eq!(lines[2]["t_s"], 2.5);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

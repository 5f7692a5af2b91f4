//! The 10 Hz `diag/stats` publisher.
//!
//! Each process keeps its [`Counters`] (plain integers it increments in its
//! loop) and its [`StageTimers`]; on every housekeeping tick it calls
//! [`StatsPublisher::publish`], which fills one [`shared_types::Stats`]
//! sample and publishes it. Computing the percentiles scans the histograms
//! (tens of µs): that is why it happens at 10 Hz on the tick, not per cycle.
//!
//! Besides the cumulative figures, each sample carries the percentiles of
//! the last completed interval of about one second (`compute_p50_1s_ns`,
//! `compute_p99_1s_ns`, `input_age_p99_1s_ns`): [`StatsPublisher::publish`]
//! closes the timers' interval when it is due
//! ([`StageTimers::close_interval`], once per ~10 ticks) before it fills
//! the sample. Nothing here allocates.

use shared_types::services::DIAG_STATS;
use shared_types::topology::ProcessSpec;
use shared_types::{Flags, Header, Stats, FLAG_LAST_CYCLE};

use crate::ipc::{IpcError, IpcNode, Output};
use crate::timing::StageTimers;

/// The rate of `diag/stats`.
pub const STATS_PERIOD: std::time::Duration = std::time::Duration::from_millis(100);

/// The counters a process loop keeps, all since start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct Counters {
    /// Cycles computed.
    pub cycles: u64,
    /// Input samples rejected by validation.
    pub rejected: u64,
    /// Input samples lost (e.g. the sum of the inputs' `InputCounters::lost`).
    pub lost: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
}

/// Publishes one [`Stats`] sample per call on `diag/stats`.
#[derive(Debug)]
pub struct StatsPublisher {
    output: Output<Stats>,
    process: &'static ProcessSpec,
    pid: u32,
    heartbeat: u64,
    last_publish_ns: Option<u64>,
}

impl StatsPublisher {
    /// Creates the `diag/stats` output of `process` on `node`.
    pub fn new(node: &IpcNode, process: &'static ProcessSpec) -> Result<Self, IpcError> {
        Ok(StatsPublisher {
            output: node.output::<Stats>(DIAG_STATS)?,
            process,
            pid: std::process::id(),
            heartbeat: 0,
            last_publish_ns: None,
        })
    }

    /// The sample [`Self::publish`] would send now (for tests and logs),
    /// with the interval figures of the last interval `timers` closed.
    pub fn sample(&self, counters: &Counters, timers: &StageTimers, now_ns: u64) -> Stats {
        let interval = timers.last_interval();
        Stats {
            header: Header {
                origin_ns: now_ns,
                ..Header::default()
            },
            process: self.process.code,
            pid: self.pid,
            cycles: counters.cycles,
            rejected: counters.rejected,
            lost: counters.lost,
            deadline_misses: counters.deadline_misses,
            input_age_p99_ns: timers.value_at_quantile_ns(StageTimers::INPUT_AGE, 0.99),
            compute_p99_ns: timers.value_at_quantile_ns(StageTimers::COMPUTE, 0.99),
            compute_max_ns: timers.max_ns(StageTimers::COMPUTE),
            heartbeat: self.heartbeat + 1,
            compute_p50_1s_ns: interval.compute_p50_ns,
            compute_p99_1s_ns: interval.compute_p99_ns,
            input_age_p99_1s_ns: interval.input_age_p99_ns,
        }
    }

    /// Publishes the stats now (header stamped with `now_ns`, own sequence
    /// and epoch), heartbeat +1; first closes the timers' ~1 s interval if
    /// it is due ([`StageTimers::close_interval`]).
    pub fn publish(
        &mut self,
        counters: &Counters,
        timers: &StageTimers,
        now_ns: u64,
    ) -> Result<(), IpcError> {
        self.publish_flagged(counters, timers, now_ns, 0)
    }

    /// Publishes the stats now, flagged [`FLAG_LAST_CYCLE`]: the clock's
    /// last heartbeat, after the scenario's last cycle (the supervisor then
    /// watches the exit that follows for death only).
    pub fn publish_last(
        &mut self,
        counters: &Counters,
        timers: &StageTimers,
        now_ns: u64,
    ) -> Result<(), IpcError> {
        self.publish_flagged(counters, timers, now_ns, FLAG_LAST_CYCLE)
    }

    fn publish_flagged(
        &mut self,
        counters: &Counters,
        timers: &StageTimers,
        now_ns: u64,
        flags: Flags,
    ) -> Result<(), IpcError> {
        timers.close_interval(now_ns);
        let mut sample = self.sample(counters, timers, now_ns);
        sample.header.flags |= flags;
        self.heartbeat += 1;
        self.last_publish_ns = Some(now_ns);
        self.output.publish_stamped(sample, now_ns)
    }

    /// Publishes if [`STATS_PERIOD`] has passed since the last publication
    /// (for loops without a housekeeping tick). Returns whether it published.
    pub fn publish_if_due(
        &mut self,
        counters: &Counters,
        timers: &StageTimers,
        now_ns: u64,
    ) -> Result<bool, IpcError> {
        let due = match self.last_publish_ns {
            Some(t) => now_ns.saturating_sub(t) >= STATS_PERIOD.as_nanos() as u64,
            None => true,
        };
        if due {
            self.publish(counters, timers, now_ns)?;
        }
        Ok(due)
    }

    /// Stats samples published so far.
    pub fn heartbeat(&self) -> u64 {
        self.heartbeat
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::topology;

    #[test]
    fn stats_carry_the_last_completed_interval() {
        let prefix = format!("swtest_statsunit_{}_", std::process::id());
        {
            let node = IpcNode::new("test_stats_interval", Some(&prefix)).expect("node");
            let input = node.input_polled::<Stats>(DIAG_STATS, 16).expect("input");
            let spec = topology::process(topology::ESTIMATOR).expect("estimator");
            let mut stats = StatsPublisher::new(&node, spec).expect("stats");
            let mut timers = StageTimers::new().expect("timers");
            let counters = Counters::default();
            let t0 = 5_000_000_000u64;
            for us in 1..=100u64 {
                timers.record(StageTimers::COMPUTE, us * 1_000);
                timers.record(StageTimers::INPUT_AGE, 30_000);
            }
            // Ten ticks at 10 Hz: the tenth closes the first interval.
            for k in 0..10u64 {
                stats
                    .publish(&counters, &timers, t0 + k * 100_000_000)
                    .expect("publish");
                let s = input.drain_latest().expect("drain").expect("a sample");
                assert_eq!(s.compute_p99_1s_ns, 0, "tick {k}: no interval closed yet");
            }
            stats
                .publish(&counters, &timers, t0 + 1_000_000_000)
                .expect("publish");
            let s = input.drain_latest().expect("drain").expect("a sample");
            assert!((49_900..=50_100).contains(&s.compute_p50_1s_ns), "{s:?}");
            assert!((98_900..=99_100).contains(&s.compute_p99_1s_ns), "{s:?}");
            assert!((29_900..=30_100).contains(&s.input_age_p99_1s_ns), "{s:?}");
            assert_eq!(s.compute_p99_ns, s.compute_p99_1s_ns);
            // The next second without a cycle: zeros, cumulative unchanged.
            stats
                .publish(&counters, &timers, t0 + 2_000_000_000)
                .expect("publish");
            let s2 = input.drain_latest().expect("drain").expect("a sample");
            assert_eq!(
                (
                    s2.compute_p50_1s_ns,
                    s2.compute_p99_1s_ns,
                    s2.input_age_p99_1s_ns
                ),
                (0, 0, 0)
            );
            assert_eq!(s2.compute_p99_ns, s.compute_p99_ns);
        }
        crate::ipc::remove_run_leftovers(&prefix).expect("cleanup");
    }
}

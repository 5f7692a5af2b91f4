//! What the monitor has seen of a run: per process the cumulative counters
//! of its recent `diag/stats` samples (12 s of them) and when its heartbeat
//! last advanced, and the newest `ctrl/torque`, `hw/state`, `op/status`
//! and answered command (or, for one answered before the monitor looked,
//! the last line of the run's `operator.jsonl`, which the recorder writes).
//! [`History::snapshot`] turns it into a
//! [`Snapshot`] with the pure functions of [`crate::snapshot`].
//!
//! Samples are taken by value with the monitor's time of receipt; nothing
//! here reads a clock, a file or a port.

use std::collections::{BTreeMap, VecDeque};

use shared_types::services::DIAG_STATS;
use shared_types::topology;
use shared_types::{OpMode, OpStatus, PlantSnapshot, PointingState, Refusal, Stats, TorqueCmd};

use crate::run::RunInfo;
use crate::snapshot::{
    classify, deg, degs, error_deg, finites, growth, rate_hz, secs, us_nonzero, CommandView,
    Counts, Link, Platform, ProcState, ProcessRow, Snapshot, StatusView,
};

/// Counter history kept per process (the longest window is 10 s).
pub const KEEP_NS: u64 = 12_000_000_000;
/// Stats stamped this far ahead of the monitor's clock are garbage.
const FUTURE_SLACK_NS: u64 = 1_000_000_000;

/// The windows of a snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Windows {
    /// Of the cycle rate (ns).
    pub rate_ns: u64,
    /// Of the deadline misses and lost samples (ns).
    pub count_ns: u64,
}

impl Windows {
    /// The live monitor's: rates over 1 s, counts over 10 s.
    pub const LIVE: Windows = Windows {
        rate_ns: 1_000_000_000,
        count_ns: 10_000_000_000,
    };

    /// Both over everything observed (`stillwater top --once`).
    pub fn observed(span_ns: u64) -> Windows {
        Windows {
            rate_ns: span_ns,
            count_ns: span_ns,
        }
    }
}

/// What the monitor knows about one process instance (one pid).
#[derive(Debug, Clone, Default)]
struct ProcHistory {
    pid: u32,
    points: VecDeque<Counts>,
    last: Option<Stats>,
    /// (heartbeat, receipt time of its first sample).
    heartbeat: Option<(u64, u64)>,
}

/// Everything seen so far.
#[derive(Debug, Clone)]
pub struct History {
    started_ns: u64,
    procs: BTreeMap<&'static str, ProcHistory>,
    /// Per child: its present pid and when the monitor first saw it.
    first_seen: BTreeMap<String, (u32, u64)>,
    torque: Option<(TorqueCmd, u64)>,
    plant: Option<(PlantSnapshot, u64)>,
    status: Option<(OpStatus, u64)>,
    answer: Option<(OpStatus, u64)>,
    /// The last answer of `operator.jsonl`, and its stamp.
    journal: Option<(CommandView, u64)>,
}

impl History {
    /// Nothing seen yet; observing since `now_ns`.
    pub fn new(now_ns: u64) -> Self {
        History {
            started_ns: now_ns,
            procs: BTreeMap::new(),
            first_seen: BTreeMap::new(),
            torque: None,
            plant: None,
            status: None,
            answer: None,
            journal: None,
        }
    }

    /// Since when the monitor observes (ns).
    pub fn started_ns(&self) -> u64 {
        self.started_ns
    }

    /// True once any `diag/stats` sample was taken.
    pub fn has_stats(&self) -> bool {
        self.procs.values().any(|p| p.last.is_some())
    }

    /// Notes the children of `run` at `now_ns`: a pid not seen before (a
    /// start or a restart) gets its grace before it counts as stale from
    /// now, not from when the monitor started.
    pub fn note_run(&mut self, run: &RunInfo, now_ns: u64) {
        for (name, c) in &run.children {
            if self
                .first_seen
                .get(name)
                .is_none_or(|(pid, _)| *pid != c.pid)
            {
                self.first_seen.insert(name.clone(), (c.pid, now_ns));
            }
        }
    }

    /// Takes a `diag/stats` sample received at `now_ns` if it is the
    /// present instance's (`pid` in `run`): returns whether it was taken. A
    /// new pid starts a new history (its counters start again at 0).
    pub fn take_stats(&mut self, s: &Stats, run: &RunInfo, now_ns: u64) -> bool {
        let Some(spec) = topology::by_code(s.process) else {
            return false;
        };
        if run.child(spec.name).map(|c| c.pid) != Some(s.pid) {
            return false;
        }
        let h = self.procs.entry(spec.name).or_default();
        if h.pid != s.pid {
            *h = ProcHistory {
                pid: s.pid,
                ..ProcHistory::default()
            };
        }
        let t = s.header.stamp_ns;
        let in_order = h.points.back().is_none_or(|p| t > p.t_ns);
        if !in_order || t > now_ns.saturating_add(FUTURE_SLACK_NS) {
            return false;
        }
        match h.heartbeat {
            Some((hb, _)) if s.heartbeat <= hb => {}
            _ => h.heartbeat = Some((s.heartbeat, now_ns)),
        }
        h.points.push_back(Counts {
            t_ns: t,
            cycles: s.cycles,
            deadline_misses: s.deadline_misses,
            lost: s.lost,
        });
        while h
            .points
            .front()
            .is_some_and(|p| t.saturating_sub(p.t_ns) > KEEP_NS)
        {
            h.points.pop_front();
        }
        h.last = Some(*s);
        true
    }

    /// Takes the newest `ctrl/torque` sample.
    pub fn take_torque(&mut self, t: TorqueCmd, now_ns: u64) {
        self.torque = Some((t, now_ns));
    }

    /// Takes the newest `hw/state` sample.
    pub fn take_plant(&mut self, p: PlantSnapshot, now_ns: u64) {
        self.plant = Some((p, now_ns));
    }

    /// Takes an `op/status` sample (in arrival order): the status in force,
    /// and, if it answers a command, the last answer.
    pub fn take_status(&mut self, s: OpStatus, now_ns: u64) {
        if s.command_seq != 0 {
            self.answer = Some((s, now_ns));
        }
        self.status = Some((s, now_ns));
    }

    /// Takes the last answer of the run's `operator.jsonl` (one line of
    /// it; see [`journal_answer`]).
    pub fn take_journal_line(&mut self, line: &str) {
        if let Some(j) = journal_answer(line) {
            self.journal = Some(j);
        }
    }

    /// The snapshot at `now_ns` of `run` (with its liveness as last
    /// checked); `link` and `link_error` describe the monitor's link.
    pub fn snapshot(
        &self,
        run: &RunInfo,
        link: Link,
        link_error: Option<String>,
        now_ns: u64,
        w: Windows,
    ) -> Snapshot {
        let observed = now_ns.saturating_sub(self.started_ns);
        let rate_ns = w.rate_ns.min(observed);
        let count_ns = w.count_ns.min(observed);
        // The standby chain's rows only when the run has it.
        let processes = topology::PROCESSES
            .iter()
            .filter(|spec| !spec.is_standby() || run.child(spec.name).is_some())
            .map(|spec| self.row(spec, run, now_ns, rate_ns, count_ns))
            .collect();
        Snapshot {
            run_dir: run.dir.display().to_string(),
            supervisor_pid: run.supervisor_pid,
            supervisor_alive: run.supervisor_alive,
            prefix: run.prefix.clone(),
            link,
            link_error,
            window_s: secs(observed),
            rate_window_s: secs(rate_ns),
            count_window_s: secs(count_ns),
            processes,
            platform: self.platform(now_ns),
        }
    }

    fn row(
        &self,
        spec: &topology::ProcessSpec,
        run: &RunInfo,
        now_ns: u64,
        rate_ns: u64,
        count_ns: u64,
    ) -> ProcessRow {
        let child = run.child(spec.name);
        let has_heartbeat = spec.outputs.contains(&DIAG_STATS);
        // Only the history of the present instance.
        let h = self
            .procs
            .get(spec.name)
            .filter(|h| child.is_some_and(|c| c.pid == h.pid));
        // Since the heartbeat last advanced; before the first one, since
        // the monitor first saw this pid.
        let first_seen = self
            .first_seen
            .get(spec.name)
            .filter(|(pid, _)| child.is_some_and(|c| c.pid == *pid))
            .map_or(self.started_ns, |(_, t)| *t);
        let since_advance = h
            .and_then(|h| h.heartbeat)
            .map_or(first_seen, |(_, t)| t)
            .max(self.started_ns);
        let since_advance_ns = now_ns.saturating_sub(since_advance);
        let state = match child {
            None => ProcState::Pending,
            Some(c) => classify(c.alive, has_heartbeat, since_advance_ns),
        };
        let points: Vec<Counts> = h
            .map(|h| h.points.iter().copied().collect())
            .unwrap_or_default();
        let last = h.and_then(|h| h.last);
        let running = state == ProcState::Running;
        ProcessRow {
            name: spec.name.to_string(),
            state,
            pid: child.map(|c| c.pid),
            epoch: child.map(|c| c.epoch),
            restarts: child.and_then(|c| c.restarts),
            heartbeat: h.and_then(|h| h.heartbeat).map(|(hb, _)| hb),
            stats_age_s: h
                .and_then(|h| h.heartbeat)
                .map(|(_, t)| secs(now_ns.saturating_sub(t))),
            cycles: last.map(|s| s.cycles),
            cycle_rate_hz: if running {
                rate_hz(&points, rate_ns)
            } else {
                None
            },
            compute_p50_us: last.and_then(|s| us_nonzero(s.compute_p50_1s_ns)),
            compute_p99_us: last.and_then(|s| us_nonzero(s.compute_p99_1s_ns)),
            input_age_p99_us: last.and_then(|s| us_nonzero(s.input_age_p99_1s_ns)),
            deadline_misses: growth(&points, count_ns, |c| c.deadline_misses),
            lost: growth(&points, count_ns, |c| c.lost),
        }
    }

    fn platform(&self, now_ns: u64) -> Platform {
        let age = |t: u64| secs(now_ns.saturating_sub(t));
        let mut p = Platform::default();
        if let Some((t, at)) = self.torque {
            p.attitude_deg = Some(degs(t.theta));
            p.reference_deg = Some(degs(t.theta_d));
            p.error_deg = Some(error_deg(t.theta_d, t.theta));
            p.torque_age_s = Some(age(at));
        }
        if let Some((s, at)) = self.plant {
            p.tensions_n = Some(finites(s.applied));
            p.tension_setpoints_n = Some(finites(s.setpoint));
            p.braked = Some(s.braked != 0);
            p.scenario_s = Some(secs(s.t_ns));
            p.plant_age_s = Some(age(at));
        }
        if let Some((s, at)) = self.status {
            p.status = Some(status_view(&s, age(at)));
        }
        // The newer of the answer seen and the journal's last one.
        let seen = self
            .answer
            .map(|(s, at)| (command_view(&s, age(at)), s.header.stamp_ns));
        let journal = self.journal.clone().map(|(mut c, stamp)| {
            c.age_s = age(stamp);
            (c, stamp)
        });
        p.last_command = match (seen, journal) {
            (Some(a), Some(j)) => Some(if j.1 > a.1 { j.0 } else { a.0 }),
            (a, j) => a.or(j).map(|(c, _)| c),
        };
        p
    }
}

/// The frame a pointing state's target is in.
pub fn target_frame(state: Option<PointingState>) -> Option<&'static str> {
    match state? {
        PointingState::WorldHold => Some("S"),
        PointingState::CarrierHold
        | PointingState::Parking
        | PointingState::Parked
        | PointingState::Unparking => Some("O"),
        PointingState::Scenario | PointingState::TrackSine => None,
    }
}

/// One line of `operator.jsonl` (the recorder's record of an answer,
/// degrees already) as a command view (its age 0) and its stamp
/// (CLOCK_MONOTONIC ns of the answer); `None` if it is not one.
pub fn journal_answer(line: &str) -> Option<(CommandView, u64)> {
    let v: serde_json::Value = serde_json::from_str(line.trim()).ok()?;
    let stamp = v["stamp_ns"].as_u64()?;
    let accepted = v["accepted"].as_bool()?;
    let num = |x: &serde_json::Value| x.as_f64().filter(|f| f.is_finite());
    let target = |i: usize| num(&v["target_deg"][i]);
    let mode = match v["command"].as_str() {
        Some(m) if m != "unknown" => m.to_string(),
        _ => format!("code {}", v["command_code"].as_u64().unwrap_or(0)),
    };
    let view = CommandView {
        seq: v["seq"].as_u64().unwrap_or(0),
        issuer_pid: v["issuer_pid"]
            .as_u64()
            .and_then(|p| u32::try_from(p).ok())
            .unwrap_or(0),
        mode,
        target_deg: [target(0), target(1), target(2)],
        slew_deg_s: num(&v["slew_deg_s"]),
        accepted,
        refusal: (!accepted).then(|| v["reason"].as_str().unwrap_or("unknown").to_string()),
        age_s: 0.0,
    };
    Some((view, stamp))
}

fn status_view(s: &OpStatus, age_s: f64) -> StatusView {
    let state = PointingState::from_code(s.state);
    StatusView {
        mode: state.map_or_else(|| format!("code {}", s.state), |m| m.name().to_string()),
        target_frame: target_frame(state),
        target_deg: degs(s.target),
        slew_deg_s: deg(s.slew_rad_s),
        moving: s.moving != 0,
        reference_deg: degs(s.reference),
        accepted_total: s.accepted_total,
        refused_total: s.refused_total,
        age_s,
    }
}

fn command_view(s: &OpStatus, age_s: f64) -> CommandView {
    let accepted = s.accepted == 1;
    CommandView {
        seq: s.command_seq,
        issuer_pid: s.issuer_pid,
        mode: OpMode::from_code(s.command_mode).map_or_else(
            || format!("code {}", s.command_mode),
            |m| m.name().to_string(),
        ),
        target_deg: degs(s.command_target),
        slew_deg_s: deg(s.command_slew_rad_s),
        accepted,
        refusal: (!accepted).then(|| {
            Refusal::from_code(s.reason)
                .map_or_else(|| format!("code {}", s.reason), |r| r.name().to_string())
        }),
        age_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::ChildInfo;
    use shared_types::Header;
    use std::path::PathBuf;

    const MS: u64 = 1_000_000;

    fn run() -> RunInfo {
        let mut children = BTreeMap::new();
        for (i, spec) in topology::PROCESSES.iter().enumerate() {
            if spec.name == topology::SIM_HARDWARE {
                continue; // not started yet
            }
            children.insert(
                spec.name.to_string(),
                ChildInfo {
                    pid: 1000 + i as u32,
                    epoch: 50 + i as u32,
                    restarts: Some(i as u32 % 2),
                    alive: true,
                },
            );
        }
        RunInfo {
            dir: PathBuf::from("/tmp/run"),
            supervisor_pid: 999,
            prefix: "sw999_1_".into(),
            supervisor_alive: true,
            children,
        }
    }

    fn stats(name: &str, pid: u32, t_ns: u64, cycles: u64, heartbeat: u64) -> Stats {
        Stats {
            header: Header {
                stamp_ns: t_ns,
                origin_ns: t_ns,
                ..Header::default()
            },
            process: topology::process(name).unwrap().code,
            pid,
            cycles,
            deadline_misses: cycles / 500,
            lost: cycles / 250,
            heartbeat,
            compute_p50_1s_ns: 3_000,
            compute_p99_1s_ns: 9_500,
            input_age_p99_1s_ns: 0,
            ..Stats::default()
        }
    }

    #[test]
    fn rows_states_and_windows() {
        let r = run();
        let t0 = 100_000 * MS;
        let mut h = History::new(t0);
        let est = r.child(topology::ESTIMATOR).unwrap().pid;
        let sensor = r.child(topology::SENSOR).unwrap().pid;
        for k in 0..=20u64 {
            let t = t0 + k * 100 * MS;
            assert!(h.take_stats(&stats(topology::ESTIMATOR, est, t, k * 100, k + 1), &r, t));
            // The sensor's heartbeat stops at 0.5 s.
            let hb = (k + 1).min(6);
            h.take_stats(&stats(topology::SENSOR, sensor, t, k * 100, hb), &r, t);
        }
        // A stats sample of another pid (an earlier instance) is not taken.
        let old = stats(topology::ESTIMATOR, est + 77, t0, 5, 99);
        assert!(!h.take_stats(&old, &r, t0));
        // A sample out of time order is not taken.
        let late = stats(topology::ESTIMATOR, est, t0 + 50 * MS, 5, 100);
        assert!(!h.take_stats(&late, &r, t0 + 2_000 * MS));
        let now = t0 + 2_000 * MS;
        let mut r = r;
        r.children.get_mut(topology::CONTROLLER).unwrap().alive = false;
        let s = h.snapshot(&r, Link::Connected, None, now, Windows::LIVE);
        let row = |n: &str| s.processes.iter().find(|p| p.name == n).unwrap().clone();
        assert_eq!(s.processes.len(), topology::PROCESSES.len());
        assert_eq!(s.window_s, 2.0);
        assert_eq!((s.rate_window_s, s.count_window_s), (1.0, 2.0));

        let e = row(topology::ESTIMATOR);
        assert_eq!(e.state, ProcState::Running);
        assert!((e.cycle_rate_hz.unwrap() - 1000.0).abs() < 1e-9);
        assert_eq!(e.compute_p50_us, Some(3.0));
        assert_eq!(e.compute_p99_us, Some(9.5));
        assert_eq!(e.input_age_p99_us, None); // 0: no value
                                              // Over the 2 s seen: 2000 cycles, one miss per 500, one lost per 250.
        assert_eq!(e.deadline_misses, Some(4));
        assert_eq!(e.lost, Some(8));
        assert_eq!(e.heartbeat, Some(21));
        assert_eq!(e.cycles, Some(2000));

        let sn = row(topology::SENSOR);
        assert_eq!(sn.state, ProcState::Stale);
        assert_eq!(sn.cycle_rate_hz, None);
        assert!((sn.stats_age_s.unwrap() - 1.5).abs() < 1e-9);

        assert_eq!(row(topology::CONTROLLER).state, ProcState::Dead);
        assert_eq!(row(topology::SIM_HARDWARE).state, ProcState::Pending);
        assert_eq!(row(topology::SIM_HARDWARE).pid, None);
        // No heartbeat ever, observed 2 s: stale. The recorder has none.
        assert_eq!(row(topology::ALLOCATOR).state, ProcState::Stale);
        assert_eq!(row(topology::RECORDER).state, ProcState::Running);
        assert_eq!(row(topology::RECORDER).restarts, Some(1));

        // A restarted estimator (new pid): its history starts again.
        let mut r2 = r.clone();
        r2.children.get_mut(topology::ESTIMATOR).unwrap().pid = est + 1;
        let t = now + 100 * MS;
        assert!(h.take_stats(&stats(topology::ESTIMATOR, est + 1, t, 3, 1), &r2, t));
        let s2 = h.snapshot(&r2, Link::Connected, None, t, Windows::LIVE);
        let e2 = s2.processes.iter().find(|p| p.name == "estimator").unwrap();
        assert_eq!(e2.cycles, Some(3));
        assert_eq!(e2.cycle_rate_hz, None); // one point
        assert_eq!(e2.state, ProcState::Running);

        // A restarted allocator with no heartbeat yet: its grace counts
        // from when its pid was first seen.
        r2.children.get_mut(topology::ALLOCATOR).unwrap().pid += 100;
        h.note_run(&r2, t);
        let at = |dt_ms: u64| {
            let s = h.snapshot(&r2, Link::Connected, None, t + dt_ms * MS, Windows::LIVE);
            s.processes
                .iter()
                .find(|p| p.name == topology::ALLOCATOR)
                .unwrap()
                .state
        };
        assert_eq!(at(300), ProcState::Running);
        assert_eq!(at(600), ProcState::Stale);
    }

    #[test]
    fn platform_from_samples_and_garbage() {
        let r = run();
        let mut h = History::new(0);
        let s = h.snapshot(&r, Link::Connected, None, 10, Windows::LIVE);
        assert_eq!(s.platform, Platform::default());

        let t = TorqueCmd {
            theta: [0.01, f64::NAN, 0.0],
            theta_d: [0.02, 0.0, f64::INFINITY],
            ..TorqueCmd::default()
        };
        h.take_torque(t, 5);
        let p = PlantSnapshot {
            applied: [90.0, f64::NAN, 100.0, 110.0],
            setpoint: [91.0; 4],
            braked: 1,
            t_ns: 2_500 * MS,
            ..PlantSnapshot::default()
        };
        h.take_plant(p, 5);
        // The unprompted status, an answer, then another unprompted one.
        let mut st = OpStatus {
            state: PointingState::WorldHold as u32,
            target: [0.1, 0.0, -0.1],
            moving: 1,
            ..OpStatus::default()
        };
        h.take_status(st, 6);
        st.command_seq = 42;
        st.issuer_pid = 777;
        st.command_mode = OpMode::CarrierHold as u32;
        st.command_target = [0.0, 1e307, 0.0];
        st.accepted = 0;
        st.reason = Refusal::OutOfRange as u32;
        h.take_status(st, 7);
        let mut later = st;
        later.command_seq = 0;
        later.state = 99; // unknown code
        h.take_status(later, 8);

        let s = h.snapshot(&r, Link::Connected, None, 1_000 * MS, Windows::LIVE);
        let pf = &s.platform;
        let att = pf.attitude_deg.unwrap();
        assert!((att[0].unwrap() - 0.01f64.to_degrees()).abs() < 1e-12);
        assert_eq!(att[1], None);
        let err = pf.error_deg.unwrap();
        assert!((err[0].unwrap() - 0.01f64.to_degrees()).abs() < 1e-12);
        assert_eq!((err[1], err[2]), (None, None));
        assert_eq!(pf.tensions_n.unwrap()[1], None);
        assert_eq!(pf.tensions_n.unwrap()[3], Some(110.0));
        assert_eq!(pf.braked, Some(true));
        assert_eq!(pf.scenario_s, Some(2.5));
        let status = pf.status.as_ref().unwrap();
        assert_eq!(status.mode, "code 99");
        assert_eq!(status.target_frame, None);
        let cmd = pf.last_command.as_ref().unwrap();
        assert_eq!(cmd.seq, 42);
        assert_eq!(cmd.mode, "carrier-hold");
        assert!(!cmd.accepted);
        assert_eq!(cmd.refusal.as_deref(), Some("out-of-range"));
        assert_eq!(cmd.target_deg[1], None); // 1e307 rad is inf degrees
                                             // The JSON of it: nulls for what is not finite.
        let v = serde_json::to_value(&s).unwrap();
        assert_eq!(v["platform"]["attitude_deg"][1], serde_json::Value::Null);
        assert_eq!(v["platform"]["last_command"]["refusal"], "out-of-range");
        assert_eq!(v["processes"][0]["state"], "pending");

        // An older answer in the journal does not hide the one seen; a
        // newer one does.
        let line = |stamp: u64, cmd: &str| {
            format!(
                r#"{{"accepted":true,"command":"{cmd}","command_code":5,"issuer_pid":9,"reason":null,"seq":7,"slew_deg_s":0.0,"stamp_ns":{stamp},"state":"unparking","state_target_deg":[0.0,0.0,0.0],"t_s":14.4,"target_deg":[1.0,null,0.0]}}"#
            )
        };
        h.take_journal_line(&line(0, "unpark"));
        let s = h.snapshot(&r, Link::Connected, None, 1_000 * MS, Windows::LIVE);
        assert_eq!(s.platform.last_command.unwrap().seq, 42);
        h.take_journal_line(&line(900 * MS, "unknown"));
        h.take_journal_line("not json"); // ignored
        let s = h.snapshot(&r, Link::Connected, None, 1_000 * MS, Windows::LIVE);
        let j = s.platform.last_command.unwrap();
        assert_eq!((j.seq, j.mode.as_str(), j.accepted), (7, "code 5", true));
        assert_eq!(j.target_deg, [Some(1.0), None, Some(0.0)]);
        assert!((j.age_s - 0.1).abs() < 1e-9);
        assert_eq!(
            target_frame(Some(PointingState::Parked)),
            Some("O"),
            "park's target is in {{O}}"
        );
    }
}

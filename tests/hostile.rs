//! Hostile publishers on a running stack: a test process joins the run's
//! iceoryx2 prefix and publishes broken samples (NaN, ±inf, huge values,
//! old time stamps, repeated sequence numbers, a foreign epoch, stamps that
//! make no sense) on every input service of the control path, beside the
//! real publishers, for four seconds.
//!
//! What must hold: no process crashes or restarts, every stage counts what
//! it refused (per reason), the winches never apply a non-finite or
//! out-of-range tension, the attack never brakes them, and the platform
//! tracks during and after the attack as it does without one. No latency or
//! timing figure is asserted.

use std::time::{Duration, Instant};

use launch_config::LaunchConfig;
use recorder::trace::read_trace;
use runtime::clock::monotonic_ns;
use runtime::ipc::{Input, IpcNode, Output};
use shared_types::services::{CTRL_TORQUE, EST_STATE, HW_RAW, HW_WINCH_CMD, SENSE_SAMPLE};
use shared_types::{EstState, HasHeader, RawHw, SenseSample, TorqueCmd, WinchCmd};
use stillwater_tests::steady::{
    assert_tensions_within_range, err_deg, judged, quantile, stalls, README_STEADY_DEG,
};
use stillwater_tests::{fresh_dir, json, run_prefix, shm_left, spawn_run, wait_for};

const DURATION_S: u64 = 9;
const HOSTILE_FOR: Duration = Duration::from_secs(4);

/// Every reason a receiver refuses a sample for (`rejected_by_reason`):
/// the attack provokes each of them at every receiver.
const REASONS: [&str; 6] = runtime::process::REJECT_NAMES;

/// The ways a sample is broken, in turn.
#[derive(Debug, Clone, Copy)]
enum Break {
    Nan,
    PosInf,
    NegInf,
    Huge,
    /// `origin_ns` a second ago.
    Old,
    /// An exact copy of the real sample: its sequence number repeated.
    Repeat,
    /// The real payload under another publisher's epoch.
    ForeignEpoch,
    /// `stamp_ns` before `origin_ns`.
    StampBeforeOrigin,
    /// `origin_ns` in the future.
    Future,
}

const BREAKS: [Break; 9] = [
    Break::Nan,
    Break::PosInf,
    Break::NegInf,
    Break::Huge,
    Break::Old,
    Break::Repeat,
    Break::ForeignEpoch,
    Break::StampBeforeOrigin,
    Break::Future,
];

/// A sample type the test can break: `field` is one its receiver validates.
trait Target: Copy + HasHeader + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static {
    fn field(&mut self) -> &mut [f64];
}

impl Target for RawHw {
    fn field(&mut self) -> &mut [f64] {
        &mut self.tension_meas
    }
}
impl Target for SenseSample {
    fn field(&mut self) -> &mut [f64] {
        &mut self.gyro_p
    }
}
impl Target for EstState {
    fn field(&mut self) -> &mut [f64] {
        &mut self.theta
    }
}
impl Target for TorqueCmd {
    fn field(&mut self) -> &mut [f64] {
        &mut self.torque_p
    }
}
impl Target for WinchCmd {
    fn field(&mut self) -> &mut [f64] {
        &mut self.tension
    }
}

/// Set on every hostile sample, so that the test's own subscriber can tell
/// the real publisher's samples from its own. The stack ignores the bit. It
/// refuses these samples for what they are, with one harmless exception: a
/// receiver that drains both publishers' queues at once may meet the exact
/// copy (`Repeat`) first, take it, and refuse the real one as the repeat.
/// The data is the same, and the bit then shows in the trace's flags.
const MARK: u32 = 1 << 31;

/// `real` broken as `b`. Except for `Repeat`, the header claims to be the
/// real publisher's next sample, so the payload checks are what refuses it.
fn broken<T: Target>(real: &T, b: Break) -> T {
    let mut s = *real;
    let now = monotonic_ns();
    {
        let h = s.header_mut();
        h.seq += 1;
        h.stamp_ns = h.stamp_ns.max(h.origin_ns);
    }
    match b {
        Break::Nan => s.field()[0] = f64::NAN,
        Break::PosInf => s.field()[1] = f64::INFINITY,
        Break::NegInf => s.field()[0] = f64::NEG_INFINITY,
        Break::Huge => s.field().iter_mut().for_each(|x| *x = 1e300),
        Break::Old => {
            let h = s.header_mut();
            h.origin_ns = now.saturating_sub(1_000_000_000);
            h.stamp_ns = h.origin_ns;
        }
        Break::Repeat => s = *real,
        Break::ForeignEpoch => s.header_mut().epoch ^= 0x5a5a_5a5a,
        Break::StampBeforeOrigin => {
            let h = s.header_mut();
            h.stamp_ns = h.origin_ns.saturating_sub(1);
        }
        Break::Future => {
            let h = s.header_mut();
            h.origin_ns = now + 50_000_000;
            h.stamp_ns = h.origin_ns;
        }
    }
    s.header_mut().flags |= MARK;
    s
}

/// One service under attack: the test's subscriber (to see the real
/// samples) and its own publisher.
struct Attack<T: Target> {
    seen: Input<T>,
    out: Output<T>,
    last_seq: Option<u64>,
    next: usize,
    sent: u64,
}

impl<T: Target> Attack<T> {
    fn new(node: &IpcNode, service: &'static str) -> Self {
        Attack {
            seen: node.input::<T>(service).expect("test subscriber"),
            out: node.output::<T>(service).expect("test publisher"),
            last_seq: None,
            next: 0,
            sent: 0,
        }
    }

    /// After each new real sample, one broken copy of it.
    fn poll(&mut self) {
        let Ok(Some(real)) = self.seen.drain_valid(|s| s.header().flags & MARK == 0) else {
            return;
        };
        if self.last_seq == Some(real.header().seq) {
            return;
        }
        self.last_seq = Some(real.header().seq);
        let b = BREAKS[self.next % BREAKS.len()];
        self.next += 1;
        // A notification failure still delivered the sample.
        let _ = self.out.publish(broken(&real, b));
        self.sent += 1;
    }
}

#[test]
fn hostile_samples_on_every_input_never_reach_the_winches() {
    let dir = fresh_dir("hostile");
    let duration = DURATION_S.to_string();
    let (mut run, out) = spawn_run(
        &dir,
        &[
            "--duration",
            &duration,
            "--set",
            "sensors.ideal=true",
            "--no-plots",
        ],
    );
    let prefix = run_prefix(&out);

    let sent = {
        let node = IpcNode::new("hostile-test", Some(&prefix)).expect("test node");
        let mut raw = Attack::<RawHw>::new(&node, HW_RAW);
        let mut sense = Attack::<SenseSample>::new(&node, SENSE_SAMPLE);
        let mut est = Attack::<EstState>::new(&node, EST_STATE);
        let mut torque = Attack::<TorqueCmd>::new(&node, CTRL_TORQUE);
        let mut cmd = Attack::<WinchCmd>::new(&node, HW_WINCH_CMD);
        // The clock starts once the chain is connected: wait for the first
        // real winch command, then attack.
        wait_for("the first winch command", Duration::from_secs(20), || {
            cmd.poll();
            cmd.last_seq
        });
        let t0 = Instant::now();
        while t0.elapsed() < HOSTILE_FOR {
            raw.poll();
            sense.poll();
            est.poll();
            torque.poll();
            cmd.poll();
            std::thread::sleep(Duration::from_micros(200));
        }
        [raw.sent, sense.sent, est.sent, torque.sent, cmd.sent]
    };
    println!("hostile samples sent (raw, sense, est, torque, cmd): {sent:?}");
    for n in sent {
        assert!(n > 500, "too few hostile samples sent: {sent:?}");
    }

    let status = run.wait_timeout(Duration::from_secs(60));
    let stderr = std::fs::read_to_string(dir.join("stderr.txt")).unwrap_or_default();
    assert!(status.success(), "exit {status:?}\nstderr:\n{stderr}");

    // No crash, no restart.
    let r = json(&out.join("report.json"));
    for (name, n) in r["restarts"].as_object().expect("restarts") {
        assert_eq!(n, 0, "restarts.{name}: {}", r["restarts"]);
    }
    for (name, e) in r["processes"].as_object().expect("processes") {
        assert_eq!(e["code"], 0, "{name}: {e}");
    }

    // Every stage refused, for every reason its input was broken for.
    for stage in ["sensor", "estimator", "controller", "allocator"] {
        let c = json(&out.join(format!("{stage}.counters.json")));
        let by = &c["rejected_by_reason"];
        println!("{stage}: rejected {} {by}", c["rejected"]);
        // Raw readings are range-checked per channel by the sensor stage
        // (flagged, not refused); calibrated samples and later are refused.
        let reasons = REASONS
            .iter()
            .filter(|&&r| stage != "sensor" || r != "out-of-range");
        for reason in reasons {
            assert!(
                by[reason].as_u64().unwrap_or(0) > 0,
                "{stage} refused nothing as {reason}: {c}"
            );
        }
    }
    let hw = json(&out.join("sim-hardware.counters.json"));
    println!("sim-hardware: {hw}");
    let by = &hw["rejected_by_reason"];
    for reason in REASONS {
        assert!(
            by[reason].as_u64().unwrap_or(0) > 0,
            "the drives refused nothing as {reason}: {hw}"
        );
    }

    // The winches never applied a tension that is not a number in [0, T_max].
    let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
    assert!(rows.len() > 5000, "{} rows", rows.len());
    assert_tensions_within_range(&rows);
    // The attack never brakes the drives: every brake onset of the run is
    // a stall of the host (a gap in the trace before it), counted and
    // printed, its transient left out. And the platform tracks during the
    // attack (from 1 s, after the start-up transient) and after it as the
    // lockstep simulator of the same scenario does without an attacker:
    // p90 within twice its p90 (at least twice the README's 0.0095°), and
    // never diverging (max under 0.5°).
    let stalled = stalls(&rows, 0.0, f64::INFINITY).unwrap_or_else(|e| panic!("{e}"));
    for s in &stalled {
        println!(
            "a stall of the host: no rows {:.3}..{:.3} s, brake {:?}",
            s.gap_from_s, s.gap_to_s, s.brake_s
        );
    }
    let sets = vec![
        format!("run.duration_s={DURATION_S}"),
        "sensors.ideal=true".to_string(),
    ];
    let cfg = LaunchConfig::load(None, &sets).expect("config");
    let (lockstep, _) = launch_lockstep::run(&cfg, |_| {}).expect("lockstep");
    let attack_s = HOSTILE_FOR.as_secs_f64();
    for (what, from, to) in [
        ("during the attack", 1.0, attack_s),
        ("after the attack", attack_s, DURATION_S as f64),
    ] {
        let run: Vec<f64> = judged(&rows, from, to, &stalled)
            .into_iter()
            .map(err_deg)
            .collect();
        let quiet: Vec<f64> = lockstep
            .iter()
            .filter(|r| (from..to).contains(&r.t_s))
            .map(err_deg)
            .collect();
        // At least a second of each window is judged.
        assert!(
            run.len() >= 1000,
            "{what}: only {} rows to judge ({} stalls)",
            run.len(),
            stalled.len()
        );
        let (p90, max, p90_quiet) = (
            quantile(&run, 0.9),
            quantile(&run, 1.0),
            quantile(&quiet, 0.9),
        );
        let bound = 2.0 * p90_quiet.max(README_STEADY_DEG);
        println!(
            "tracking {what} ({from}..{to} s, {} rows): p90 {p90:.4}°, max {max:.4}°; \
             lockstep p90 {p90_quiet:.4}° (bound {bound:.4}°)",
            run.len()
        );
        assert!(
            p90 <= bound && max < 0.5,
            "tracking {what}: p90 {p90:.4}°, max {max:.4}° (bound {bound:.4}°)"
        );
    }

    // Nothing of the run is left in /dev/shm.
    let left = shm_left(&prefix);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

//! Fault injection on the real stack: real processes, real signals, real
//! iceoryx2. Each test runs `stillwater run` with a fault plan into its own
//! directory and checks behaviour and safety only (restarts, fault records,
//! tensions within [0, T_max] throughout, tracking back to its steady
//! level, children gone with their supervisor, nothing left in /dev/shm).
//! No latency or timing figure is asserted.
//!
//! The runs are serialised (one stack at a time: they are real-time
//! processes on a small machine), each with the primary chain alone
//! (`[redundancy] standby = false`): what a fault costs without the
//! standby. `tests/standby.rs` has the faults with the standby chain,
//! which the default launch file runs.

use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

use recorder::trace::read_trace;
use runtime::ipc::IpcNode;
use shared_types::services::HW_TRUTH;
use shared_types::{Truth, FLAG_BRAKED};
use stillwater_tests::fault_trace;
use stillwater_tests::steady::assert_tensions_within_range;
use stillwater_tests::{
    bin, describe, fresh_dir, json, run_ideal, run_prefix, run_with_timeout, shm_left, spawn_run,
    wait_for,
};

/// The primary chain alone.
const NO_STANDBY: &str = "redundancy.standby=false";

/// [`run_ideal`] without the standby chain.
fn run(
    tag: &str,
    duration_s: u32,
    faults: &[&str],
    extra: &[&str],
) -> (std::path::PathBuf, std::process::Output) {
    let sets: Vec<&str> = std::iter::once(NO_STANDBY)
        .chain(extra.iter().copied())
        .collect();
    run_ideal(tag, duration_s, faults, &sets)
}

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

const STAGES: [&str; 5] = [
    "sim-hardware",
    "sensor",
    "estimator",
    "controller",
    "allocator",
];

/// The bounds of a fault's excursion: about twice the worst figure of its
/// kind at the sine's steepest (a fault at 3 s: killed stage 0.56–1.3°, the
/// controller's against the scenario's reference; at 4 s the README's
/// figures are half that); a stopped stage, found hung by its output lag
/// within 10 ms, costs what a killed one does (it cost 1.5–2.0° when only
/// the heartbeat found it, after 120–200 ms); sim-hardware: the plant
/// freezes, 0.01°, and moves at most 0.016° a cycle on the 5° sine.
const EXCURSION_KILLED_DEG: f64 = 2.8;
const EXCURSION_HUNG_DEG: f64 = EXCURSION_KILLED_DEG;
const EXCURSION_FROZEN_DEG: f64 = 0.02;

/// A run with one fault of `process` (`kind` as the record says) at 4 s:
/// exit 0, restarts.process == 1, nobody else restarted, the record
/// complete and consistent with the trace, the drives braked during a
/// stage's outage, the excursion bounded, the trace safe and recovered.
fn one_fault(process: &str, fault: &str, kind: &str) {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run(&format!("fault-{kind}-{process}"), 9, &[fault], &[]);
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    for p in STAGES.iter().chain(&["recorder"]) {
        let want = u64::from(*p == process);
        assert_eq!(r["restarts"][p], want, "restarts.{p}: {}", r["restarts"]);
    }
    let faults = r["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 1, "{faults:?}");
    let f = &faults[0];
    println!("{process} {kind}: {f}");
    assert_eq!(f["process"], process);
    assert_eq!(f["kind"], kind, "{f}");
    // A hung stage is found by its output lag (its input came, its output
    // did not); sim-hardware, whose input is the chain's, by its heartbeat.
    let by = match kind {
        "hung" if process == "sim-hardware" => "heartbeat",
        "hung" => "output lag",
        _ => "exit",
    };
    assert_eq!(f["detected_by"], by, "{f}");
    for k in [
        "time_s",
        "detected_after_ms",
        "restarted_after_ms",
        "outage_ms",
        "peak_excursion_deg",
        "recovery_s",
    ] {
        assert!(f[k].as_f64().is_some_and(f64::is_finite), "{k} in {f}");
    }
    // The plan fires at scenario time 4 s, not before, and detection,
    // restart and outage come after the fault, in that order.
    let t0 = f["time_s"].as_f64().unwrap();
    assert!((4.0 - 1e-3..9.0).contains(&t0), "{f}");
    let ms = |k: &str| f[k].as_f64().unwrap();
    assert!(
        0.0 <= ms("detected_after_ms") && ms("detected_after_ms") <= ms("restarted_after_ms"),
        "{f}"
    );
    for (name, e) in r["processes"].as_object().unwrap() {
        assert_eq!(e["code"], 0, "{name}: {e}");
    }
    let judged = fault_trace::check(&out, 9.0);
    let excursion = judged.excursion_deg;
    let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
    if process == "sim-hardware" {
        // The plant froze while it was down and the new sim-hardware
        // resumed it where it was, at the cycle after the last one it
        // published: scenario time has no gap, and the attitude does not
        // jump there (a reset plant would restart from 0°, degrees away),
        // nor is there an excursion to re-converge from.
        let hw = json(&out.join("sim-hardware.counters.json"));
        let resumed = hw["resumed_after_cycle"].as_u64().unwrap_or_else(|| {
            panic!("the restarted sim-hardware did not resume from the plant's state: {hw}")
        });
        let at = |c: u64| rows.iter().find(|r| (r.t_s * 1e3).round() as u64 >= c);
        let (before, after) = (
            rows.iter()
                .rev()
                .find(|r| (r.t_s * 1e3).round() as u64 <= resumed)
                .expect("a row before the resume"),
            at(resumed + 1).expect("a row after the resume"),
        );
        let cycles = ((after.t_s - before.t_s) * 1e3).round();
        let jump = (0..3)
            .map(|i| (after.actual()[i] - before.actual()[i]).abs())
            .fold(0.0, f64::max);
        println!(
            "resumed after cycle {resumed}: the attitude moved {jump:.4}° over the {cycles} \
             cycles {:.3}..{:.3} s; excursion {excursion:.4}°",
            before.t_s, after.t_s
        );
        assert!(
            jump < EXCURSION_FROZEN_DEG * cycles.max(1.0),
            "the attitude jumped {jump}° across the resume"
        );
        assert!(
            excursion < EXCURSION_FROZEN_DEG,
            "excursion {excursion}° after sim-hardware's fault"
        );
    } else {
        // A stage's outage leaves the drives without commands: they brake,
        // and the first rows after the outage carry FLAG_BRAKED.
        let outage_s = ms("outage_ms") * 1e-3;
        assert!(
            rows.iter()
                .any(|r| (t0..t0 + outage_s + 0.05).contains(&r.t_s) && r.flags & FLAG_BRAKED != 0),
            "the drives did not brake in the {process} fault's outage ({t0} s + {outage_s} s)"
        );
        let bound = if kind == "hung" {
            EXCURSION_HUNG_DEG
        } else {
            EXCURSION_KILLED_DEG
        };
        assert!(
            excursion <= bound,
            "the {process} fault's excursion {:.3}° exceeds {bound}°",
            excursion
        );
        if process == "controller" {
            let camera = fault_trace::against_the_scenario(&rows, t0, &judged.host_stalls);
            println!("controller {kind}: off the scenario's reference by up to {camera:.3}°");
            assert!(
                camera <= bound,
                "the camera left the scenario's reference by {camera:.3}° (bound {bound}°)"
            );
        }
    }
}

#[test]
fn kill_sim_hardware_resumes_the_plant() {
    one_fault("sim-hardware", "kill sim-hardware @4s", "killed");
}

#[test]
fn kill_sensor() {
    one_fault("sensor", "kill sensor @4s", "killed");
}

#[test]
fn kill_estimator() {
    one_fault("estimator", "kill estimator @4s", "killed");
}

#[test]
fn kill_controller() {
    one_fault("controller", "kill controller @4s", "killed");
}

#[test]
fn kill_allocator() {
    one_fault("allocator", "kill allocator @4s", "killed");
}

#[test]
fn stop_controller_is_a_hang() {
    one_fault("controller", "stop controller @4s for 400ms", "hung");
}

#[test]
fn stop_estimator_is_a_hang() {
    one_fault("estimator", "stop estimator @4s for 400ms", "hung");
}

#[test]
fn stop_sim_hardware_is_a_hang() {
    one_fault("sim-hardware", "stop sim-hardware @4s for 400ms", "hung");
}

#[test]
fn stop_sensor_is_a_hang() {
    one_fault("sensor", "stop sensor @4s for 400ms", "hung");
}

#[test]
fn stop_allocator_is_a_hang() {
    one_fault("allocator", "stop allocator @4s for 400ms", "hung");
}

#[test]
fn two_processes_killed_at_once() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run(
        "fault-two",
        9,
        &["kill controller @4s", "kill estimator @4s"],
        &[],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    assert_eq!(r["restarts"]["controller"], 1, "{}", r["restarts"]);
    assert_eq!(r["restarts"]["estimator"], 1, "{}", r["restarts"]);
    for p in ["sim-hardware", "sensor", "allocator", "recorder"] {
        assert_eq!(r["restarts"][p], 0, "{}", r["restarts"]);
    }
    assert_eq!(r["faults"].as_array().unwrap().len(), 2, "{}", r["faults"]);
    fault_trace::check(&out, 9.0);
}

fn pid_gone(pid: u64) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        // A zombie waiting for a reaper has exited.
        Ok(s) => s
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|st| st == "Z" || st == "X"),
    }
}

fn child_pids(out: &Path) -> Vec<(String, u64)> {
    let s = json(&out.join("supervisor.json"));
    s["children"]
        .as_object()
        .expect("children")
        .iter()
        .map(|(n, v)| (n.clone(), v["pid"].as_u64().expect("pid")))
        .collect()
}

#[test]
fn a_spent_restart_budget_stops_the_stack() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run(
        "fault-budget",
        8,
        &[
            "kill controller @1.5s",
            "kill controller @3s",
            "kill controller @4.5s",
        ],
        &["supervisor.restart_budget=2"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let text = describe(&o);
    assert!(text.contains("restart budget"), "{text}");
    assert!(text.contains("controller"), "{text}");
    let r = json(&out.join("report.json"));
    assert_eq!(r["restarts"]["controller"], 2, "{}", r["restarts"]);
    assert_eq!(r["faults"].as_array().unwrap().len(), 3, "{}", r["faults"]);
    assert!(
        r["warnings"].to_string().contains("restart budget"),
        "{}",
        r["warnings"]
    );
    for (name, pid) in child_pids(&out) {
        assert!(pid_gone(pid), "{name} (pid {pid}) still runs");
    }
    // Stopped before the end of the scenario; sim-hardware braked.
    let hw = json(&out.join("sim-hardware.counters.json"));
    assert_eq!(hw["braked_at_exit"], true, "{hw}");
    assert!(hw["cycles"].as_u64().unwrap() < 8000, "{hw}");
    assert_tensions_within_range(&read_trace(&out.join("trace.csv")).expect("trace"));
}

#[test]
fn children_die_with_a_killed_supervisor_and_leave_nothing() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run("fault-supervisor", 6, &["kill-supervisor @2s"], &[]);
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(o.status.signal(), Some(9), "{}", describe(&o));
    let sup = json(&out.join("supervisor.json"));
    let prefix = sup["prefix"].as_str().expect("prefix").to_string();
    let pids = child_pids(&out);
    assert_eq!(pids.len(), 6, "{pids:?}");
    // They go (a liveness timeout, not a figure): that they went because
    // their parent died, not at the end of the scenario, says sim-hardware's
    // own record below.
    wait_for("the children to exit", Duration::from_secs(30), || {
        pids.iter().all(|(_, p)| pid_gone(*p)).then_some(())
    });
    // sim-hardware died with SIGTERM: it braked and said so.
    let hw = json(&out.join("sim-hardware.counters.json"));
    assert_eq!(hw["braked_at_exit"], true, "{hw}");
    assert_eq!(hw["stopped_by"], "signal", "{hw}");
    assert!(
        hw["cycles"].as_u64().is_some_and(|c| c < 6000),
        "sim-hardware ran its scenario to the end: {hw}"
    );

    // The next run cleans what the dead one left.
    let (_out2, o2) = run("fault-supervisor-next", 1, &[], &[]);
    assert!(o2.status.success(), "{}", describe(&o2));
    let left = shm_left(&prefix);
    assert!(left.is_empty(), "left in /dev/shm of {prefix}: {left:?}");
}

#[test]
fn inject_kills_a_process_of_a_running_stack() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = fresh_dir("fault-inject");
    let (mut run, out) = spawn_run(
        &dir,
        &[
            "--duration",
            "9",
            "--set",
            NO_STANDBY,
            "--set",
            "sensors.ideal=true",
            "--no-plots",
        ],
    );
    let prefix = run_prefix(&out);
    // 4 s into the scenario, by the plant's own clock (hw/truth); the
    // plant's cycle once `inject` has returned.
    let cycle_after = {
        let node = IpcNode::new("inject-test", Some(&prefix)).expect("test node");
        let truth = node.input::<Truth>(HW_TRUTH).expect("subscriber");
        let mut latest = || truth.drain_latest().ok().flatten().map(|t| t.header.cycle);
        wait_for("cycle 4000", Duration::from_secs(30), || {
            latest().filter(|&c| c >= 4000)
        });
        let o = run_with_timeout(
            Command::new(bin("stillwater"))
                .args(["inject", "controller", "--signal", "KILL", "--run"])
                .arg(&out),
            Duration::from_secs(20),
        );
        assert!(o.status.success(), "inject: {}", describe(&o));
        wait_for(
            "a cycle after the kill",
            Duration::from_secs(30),
            &mut latest,
        )
    };
    let status = run.wait_timeout(Duration::from_secs(90));
    let stderr = std::fs::read_to_string(dir.join("stderr.txt")).unwrap_or_default();
    assert!(status.success(), "exit {status:?}\nstderr:\n{stderr}");

    let r = json(&out.join("report.json"));
    assert_eq!(r["restarts"]["controller"], 1, "{}", r["restarts"]);
    let faults = r["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 1, "{faults:?}");
    let f = &faults[0];
    println!("inject: {f}");
    assert_eq!(f["process"], "controller", "{f}");
    assert_eq!(f["kind"], "killed", "{f}");
    // The kill came after the plant's cycle 4000 was seen and before the
    // cycle it had reached when `inject` returned; the supervisor stamps the
    // fault when it sees the death, before the new controller is up.
    let at = f["time_s"].as_f64().expect("time_s");
    let latest = cycle_after as f64 * 1e-3
        + f["restarted_after_ms"]
            .as_f64()
            .expect("restarted_after_ms")
            * 1e-3;
    assert!(
        (4.0..=latest).contains(&at),
        "fault at {at} s: killed between 4 s and {} s, restarted by {latest} s: {f}",
        cycle_after as f64 * 1e-3
    );
    fault_trace::check(&out, 9.0);
    let left = shm_left(&prefix);
    assert!(left.is_empty(), "left in /dev/shm of {prefix}: {left:?}");
}

#[test]
fn kill_recorder_the_trace_goes_on() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run("fault-recorder", 9, &["kill recorder @4s"], &[]);
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    for p in STAGES {
        assert_eq!(r["restarts"][p], 0, "{}", r["restarts"]);
    }
    assert_eq!(r["restarts"]["recorder"], 1, "{}", r["restarts"]);
    let faults = r["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 1, "{faults:?}");
    println!("recorder killed: {}", faults[0]);
    assert_eq!(faults[0]["process"], "recorder");
    // The restarted recorder appends to the same trace: rows before the
    // kill, after it, to the end, in order; the one long gap is the
    // recorder's absence: it spans the kill and ends once the new recorder
    // is up (its `.ready`, from the fault record, plus the rows it still
    // completes from its inputs' buffers).
    let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
    assert!(
        rows.windows(2).all(|w| w[0].t_s < w[1].t_s),
        "rows out of order"
    );
    assert!(rows.iter().any(|r| r.t_s >= 8.5), "the trace stops early");
    let f = &faults[0];
    let t0 = f["time_s"].as_f64().expect("time_s");
    let up = t0
        + f["restarted_after_ms"]
            .as_f64()
            .expect("restarted_after_ms")
            * 1e-3;
    let (g0, g1) = rows
        .windows(2)
        .map(|w| (w[0].t_s, w[1].t_s))
        .max_by(|a, b| (a.1 - a.0).total_cmp(&(b.1 - b.0)))
        .expect("rows");
    println!("the trace's gap: {g0:.3}..{g1:.3} s; killed at {t0:.3} s, up again at {up:.3} s");
    assert!(
        g0 <= t0 && t0 <= g1 && g1 <= up + 0.1,
        "the trace's gap {g0:.3}..{g1:.3} s is not the recorder's absence {t0:.3}..{up:.3} s"
    );
    fault_trace::check(&out, 9.0);
}

#[test]
fn bad_fault_plans_are_refused_before_anything_starts() {
    for (fault, key) in [
        ("kill nobody @1s", "--fault[0] (process)"),
        ("kill controller @-1s", "--fault[0] (at_s)"),
        ("kill controller @9s", "--fault[0] (at_s)"),
        ("stop controller @1s", "--fault[0] (for_ms)"),
        ("explode controller @1s", "--fault[0] (kind)"),
    ] {
        let out = fresh_dir("fault-bad").join("run");
        let o = run_with_timeout(
            Command::new(bin("stillwater"))
                .args(["run", "--duration", "2", "--fault", fault, "--out"])
                .arg(&out),
            Duration::from_secs(30),
        );
        assert_eq!(o.status.code(), Some(2), "{fault}: {}", describe(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(key), "{fault}: {err}");
        assert!(
            !out.join("recorder.log").exists(),
            "{fault}: something started"
        );
    }
    // The same from a launch file's [[faults]].
    let d = fresh_dir("fault-bad-file");
    let file = d.join("launch.toml");
    std::fs::write(
        &file,
        "[[faults]]\nat_s = 1.0\nkind = \"kill\"\nprocess = \"nobody\"\n",
    )
    .unwrap();
    let o = run_with_timeout(
        Command::new(bin("stillwater"))
            .arg("run")
            .arg(&file)
            .args(["--duration", "2", "--out"])
            .arg(d.join("run")),
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("faults[0].process"),
        "{}",
        describe(&o)
    );
}

/// `stall @4s for 30ms`: every stage stopped at once for 30 ms (as a stall
/// of the host stops the chain) while sim-hardware ticks on. No process
/// is taken for hung or restarted; the drives brake (the timeout is
/// 20 ms) and leave the brake within 50 ms of the stall's end; after the
/// release the error stays within 0.2° and is back under 0.05° within
/// 0.3 s (what `tests/brake.rs` shows of the same stall in lockstep). The
/// host's own stalls after it are counted and left out (`tests/steady.rs`).
#[test]
fn a_stall_of_the_whole_chain_brakes_briefly_and_costs_little() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run("fault-stall", 8, &["stall @4s for 30ms"], &[]);
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    assert_eq!(
        r["faults"].as_array().map(Vec::len),
        Some(0),
        "{}",
        r["faults"]
    );
    for p in STAGES.iter().chain(&["recorder"]) {
        assert_eq!(r["restarts"][p], 0, "restarts.{p}: {}", r["restarts"]);
    }
    fault_trace::check_stall(&out);
}

//! Fault injection on the real stack: real processes, real signals, real
//! iceoryx2. Each test runs `stillwater run` with a fault plan into its own
//! directory and checks behaviour and safety only (restarts, fault records,
//! tensions within [0, T_max] throughout, tracking back to its steady
//! level, children gone with their supervisor, nothing left in /dev/shm).
//! No latency or timing figure is asserted.
//!
//! The runs are serialised (one stack at a time: they are real-time
//! processes on a small machine).

use std::path::Path;
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use recorder::trace::{read_trace, TraceRow};
use runtime::ipc::IpcNode;
use shared_types::services::HW_TRUTH;
use shared_types::{Truth, FLAG_BRAKED};
use stillwater_tests::{
    bin, fresh_dir, json, run_prefix, run_with_timeout, shm_left, spawn_run, wait_for,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

const STAGES: [&str; 5] = [
    "sim-hardware",
    "sensor",
    "estimator",
    "controller",
    "allocator",
];
const T_MAX_N: f64 = 200.0;

/// `stillwater run` of `duration_s` with ideal sensors and `faults`.
fn run(
    tag: &str,
    duration_s: u32,
    faults: &[&str],
    extra: &[&str],
) -> (std::path::PathBuf, Output) {
    let out = fresh_dir(tag).join("run");
    let mut cmd = Command::new(bin("stillwater"));
    cmd.args([
        "run",
        "--duration",
        &duration_s.to_string(),
        "--set",
        "sensors.ideal=true",
        "--no-plots",
    ]);
    for f in faults {
        cmd.arg("--fault").arg(f);
    }
    for s in extra {
        cmd.arg("--set").arg(s);
    }
    cmd.arg("--out").arg(&out);
    let o = run_with_timeout(&mut cmd, Duration::from_secs(u64::from(duration_s) + 90));
    (out, o)
}

fn describe(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn err_deg(r: &TraceRow) -> f64 {
    let (a, d) = (r.actual(), r.desired());
    (0..3).map(|i| (a[i] - d[i]).abs()).fold(0.0, f64::max)
}

/// The safety and recovery checks on a finished run's trace: every tension
/// finite and in [0, T_max] (before, during and after the outage), and,
/// from the latest recovery the report records (fault time + `recovery_s`,
/// which must exist) to the end of the run, the tracking error (its 90th
/// percentile; no divergence: max under 1°) within twice the run's own
/// steady level before the fault (max over [1.5 s, `fault_s`)) or 0.05°,
/// whichever is larger.
///
/// If the drives brake again after the recovery, the window ends there: a
/// stall of this shared 2-CPU host (tens of ms without a cycle: sim-hardware
/// counts the missing commands) brakes the drives by design, and that
/// transient is not the fault's.
fn check_trace(out: &Path, fault_s: f64, duration_s: f64) {
    let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
    assert!(rows.len() > 1000, "{} rows", rows.len());
    for r in &rows {
        for t in r.tensions() {
            assert!(
                t.is_finite() && (0.0..=T_MAX_N).contains(&t),
                "tension {t} N at t = {} s outside [0, {T_MAX_N}]",
                r.t_s
            );
        }
    }
    assert!(
        rows.iter().any(|r| r.t_s >= duration_s - 0.5),
        "the trace does not reach the end of the run"
    );
    let report = json(&out.join("report.json"));
    let recovered = report["faults"]
        .as_array()
        .expect("faults")
        .iter()
        .map(|f| {
            let t = f["time_s"].as_f64().expect("time_s");
            let rec = f["recovery_s"]
                .as_f64()
                .unwrap_or_else(|| panic!("no recovery recorded: {f}"));
            t + rec
        })
        .fold(fault_s, f64::max);
    let before = rows
        .iter()
        .filter(|r| r.t_s >= 1.5 && r.t_s < fault_s)
        .map(err_deg)
        .fold(0.0, f64::max);
    let bound = 2.0 * before.max(0.05);
    let after: Vec<&TraceRow> = rows.iter().filter(|r| r.t_s >= recovered).collect();
    // A new brake onset (the drives may still be releasing from the fault's
    // own brake as the recovery starts: that is not an onset).
    let braked = |r: &TraceRow| r.flags & FLAG_BRAKED != 0;
    let end = (1..after.len())
        .find(|&i| braked(after[i]) && !braked(after[i - 1]))
        .unwrap_or(after.len());
    if end < after.len() {
        println!(
            "the drives braked again at t = {} s (a host stall): the steady check ends there",
            after[end].t_s
        );
    }
    let mut window: Vec<f64> = after[..end].iter().map(|r| err_deg(r)).collect();
    if window.is_empty() {
        return;
    }
    window.sort_by(f64::total_cmp);
    let p90 = window[window.len() * 9 / 10];
    let max = *window.last().unwrap();
    assert!(
        p90 <= bound && max < 1.0,
        "tracking error from the recovery at {recovered:.3} s: p90 {p90:.4}°, max {max:.4}°; \
         steady before the fault {before:.4}° (bound {bound:.4}°)"
    );
}

/// A run with one fault of `process` (`kind` as the record says): exit 0,
/// restarts.process == 1, nobody else restarted, the record complete, the
/// trace safe and recovered.
fn one_fault(process: &str, fault: &str, kind: &str) {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run(&format!("fault-{kind}-{process}"), 8, &[fault], &[]);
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
    assert!((2.9..3.5).contains(&f["time_s"].as_f64().unwrap()), "{f}");
    for (name, e) in r["processes"].as_object().unwrap() {
        assert_eq!(e["code"], 0, "{name}: {e}");
    }
    // A stage's outage leaves the drives without commands: they brake (and
    // the trace's rows carry FLAG_BRAKED) within the fault's first second
    // and a half. A sim-hardware fault freezes the simulated plant instead.
    if process != "sim-hardware" {
        let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
        let t0 = f["time_s"].as_f64().unwrap();
        assert!(
            rows.iter()
                .any(|r| r.t_s >= t0 && r.t_s < t0 + 1.5 && r.flags & FLAG_BRAKED != 0),
            "the drives did not brake after the {process} fault at {t0} s"
        );
    }
    check_trace(&out, 3.0, 8.0);
}

#[test]
fn kill_sim_hardware_resumes_the_plant() {
    one_fault("sim-hardware", "kill sim-hardware @3s", "killed");
}

#[test]
fn kill_sensor() {
    one_fault("sensor", "kill sensor @3s", "killed");
}

#[test]
fn kill_estimator() {
    one_fault("estimator", "kill estimator @3s", "killed");
}

#[test]
fn kill_controller() {
    one_fault("controller", "kill controller @3s", "killed");
}

#[test]
fn kill_allocator() {
    one_fault("allocator", "kill allocator @3s", "killed");
}

#[test]
fn stop_controller_is_a_hang() {
    one_fault("controller", "stop controller @3s for 400ms", "hung");
}

#[test]
fn stop_estimator_is_a_hang() {
    one_fault("estimator", "stop estimator @3s for 400ms", "hung");
}

#[test]
fn stop_sim_hardware_is_a_hang() {
    one_fault("sim-hardware", "stop sim-hardware @3s for 400ms", "hung");
}

#[test]
fn stop_sensor_is_a_hang() {
    one_fault("sensor", "stop sensor @3s for 400ms", "hung");
}

#[test]
fn stop_allocator_is_a_hang() {
    one_fault("allocator", "stop allocator @3s for 400ms", "hung");
}

#[test]
fn two_processes_killed_at_once() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run(
        "fault-two",
        8,
        &["kill controller @3s", "kill estimator @3s"],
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
    check_trace(&out, 3.0, 8.0);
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
    let rows = read_trace(&out.join("trace.csv")).expect("trace");
    for r in &rows {
        for t in r.tensions() {
            assert!(t.is_finite() && (0.0..=T_MAX_N).contains(&t), "{t}");
        }
    }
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
    let t0 = Instant::now();
    loop {
        let alive: Vec<_> = pids.iter().filter(|(_, p)| !pid_gone(*p)).collect();
        if alive.is_empty() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "children still alive 2 s after their supervisor was killed: {alive:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // sim-hardware died with SIGTERM: it braked and said so.
    let hw = json(&out.join("sim-hardware.counters.json"));
    assert_eq!(hw["braked_at_exit"], true, "{hw}");
    assert_eq!(hw["stopped_by"], "signal", "{hw}");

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
            "8",
            "--set",
            "sensors.ideal=true",
            "--no-plots",
        ],
    );
    let prefix = run_prefix(&out);
    // 2 s into the scenario, by the plant's own clock (hw/truth).
    {
        let node = IpcNode::new("inject-test", Some(&prefix)).expect("test node");
        let truth = node.input::<Truth>(HW_TRUTH).expect("subscriber");
        wait_for("cycle 2000", Duration::from_secs(30), || {
            let t = truth.drain_latest().ok().flatten()?;
            (t.header.cycle >= 2000).then_some(())
        });
    }
    let o = run_with_timeout(
        Command::new(bin("stillwater"))
            .args(["inject", "controller", "--signal", "KILL", "--run"])
            .arg(&out),
        Duration::from_secs(20),
    );
    assert!(o.status.success(), "inject: {}", describe(&o));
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
    let at = f["time_s"].as_f64().expect("time_s");
    assert!((2.0..3.0).contains(&at), "{f}");
    check_trace(&out, at, 8.0);
    let left = shm_left(&prefix);
    assert!(left.is_empty(), "left in /dev/shm of {prefix}: {left:?}");
}

#[test]
fn kill_recorder_the_trace_goes_on() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run("fault-recorder", 8, &["kill recorder @3s"], &[]);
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
    // kill, after it, to the end, in order, and the gap no longer than the
    // restart (bounded loosely: it is the host's time, not asserted as a
    // figure).
    let rows = read_trace(&out.join("trace.csv")).expect("trace.csv");
    assert!(
        rows.windows(2).all(|w| w[0].t_s < w[1].t_s),
        "rows out of order"
    );
    assert!(rows.iter().any(|r| r.t_s < 3.0));
    assert!(rows.iter().any(|r| r.t_s >= 7.5), "the trace stops early");
    let gap = rows
        .windows(2)
        .map(|w| w[1].t_s - w[0].t_s)
        .fold(0.0, f64::max);
    assert!(gap < 2.0, "a gap of {gap} s in the trace");
    check_trace(&out, 3.0, 8.0);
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

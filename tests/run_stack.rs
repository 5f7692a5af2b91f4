//! `stillwater run`: the real process stack end to end (supervisor,
//! recorder, the five processes over iceoryx2), checked for behaviour only:
//! cycles, histograms present and ordered, the trajectory of the lockstep
//! simulator reproduced, nothing left in /dev/shm; and launch files that
//! make no sense refused before anything starts. No test asserts a latency
//! bound (timing is measured by benchmarks, not asserted).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use launch_config::LaunchConfig;
use launch_lockstep::Chain;
use recorder::trace::{read_trace, TraceRow};
use stillwater_tests::{bin, fresh_dir, run_with_timeout};

fn stillwater() -> Command {
    Command::new(bin("stillwater"))
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

const PROCESSES: [&str; 6] = [
    "recorder",
    "sensor",
    "estimator",
    "controller",
    "allocator",
    "sim-hardware",
];
const PCTS: [&str; 5] = ["p50", "p99", "p999", "p9999", "max"];

fn assert_ordered_summary(s: &serde_json::Value, what: &str) {
    assert!(s["count"].as_u64().unwrap_or(0) > 0, "{what}: empty: {s}");
    let v: Vec<f64> = PCTS
        .iter()
        .map(|p| {
            s[*p]
                .as_f64()
                .unwrap_or_else(|| panic!("{what}: no {p} in {s}"))
        })
        .collect();
    assert!(
        v.windows(2).all(|w| w[0] <= w[1]),
        "{what}: percentiles not ordered: {s}"
    );
    assert!(v[0] >= 0.0, "{what}: {s}");
}

/// Rows by cycle (t_s in ms).
fn by_cycle(rows: &[TraceRow]) -> BTreeMap<u64, TraceRow> {
    rows.iter()
        .map(|r| ((r.t_s * 1000.0).round() as u64, *r))
        .collect()
}

fn max_abs_tracking(rows: &BTreeMap<u64, TraceRow>, from_cycle: u64) -> f64 {
    rows.range(from_cycle..)
        .flat_map(|(_, r)| {
            let (a, d) = (r.actual(), r.desired());
            (0..3).map(move |i| (a[i] - d[i]).abs())
        })
        .fold(0.0, f64::max)
}

/// One `stillwater run` of the 3 s scenario into `out`, checked for
/// everything but the trajectory; its report and trace.
fn run_and_check(out: &Path) -> (serde_json::Value, Vec<TraceRow>) {
    let o = run_with_timeout(
        stillwater()
            .args([
                "run",
                "--duration",
                "3",
                "--set",
                "sensors.ideal=true",
                // the primary chain alone, which the lockstep simulator
                // chains: a cycle the standby served is its own trajectory
                "--set",
                "redundancy.standby=false",
                "--out",
            ])
            .arg(out),
        Duration::from_secs(120),
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "exit {:?}\nstdout:\n{stdout}\nstderr:\n{stderr}",
        o.status
    );
    println!("{stdout}");
    assert!(stdout.contains("end to end"), "{stdout}");

    let r = json(&out.join("report.json"));
    assert_eq!(r["cycles"], 3000, "{r}");
    assert_eq!(r["deadline_us"], 800);
    for k in ["deadline_misses", "missing_commands", "lost_samples"] {
        assert!(r[k].is_u64(), "{k} missing in {r}");
    }
    assert_ordered_summary(&r["e2e_latency_us"], "e2e_latency_us");
    assert_ordered_summary(&r["tick_jitter_us"], "tick_jitter_us");
    let e2e_count = r["e2e_latency_us"]["count"].as_u64().unwrap();
    let missing = r["missing_commands"].as_u64().unwrap();
    assert_eq!(
        e2e_count + missing,
        3000,
        "every cycle has a command or counts as missing: {r}"
    );
    for p in PROCESSES {
        assert!(
            out.join(format!("{p}.hist.json")).is_file(),
            "{p}.hist.json"
        );
        assert!(
            out.join(format!("{p}.compute.hgrm")).is_file(),
            "{p}.compute.hgrm"
        );
        assert_ordered_summary(&r["stages"][p]["compute_us"], &format!("{p} compute"));
        assert_eq!(r["processes"][p]["code"], 0, "{p}: {}", r["processes"][p]);
        assert!(r["rt"][p]["in_effect"]["policy"].is_string(), "rt.{p}");
    }
    for p in ["sensor", "estimator", "controller", "allocator"] {
        assert_ordered_summary(&r["stages"][p]["input_age_us"], &format!("{p} input age"));
    }
    for f in [
        "latency_e2e.svg",
        "latency_input_age.svg",
        "latency_compute.svg",
        "tick_jitter_hist.svg",
        "attitude.svg",
        "launch.toml",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Nothing of the run is left in shared memory.
    let prefix = r["prefix"].as_str().expect("prefix").to_string();
    assert!(prefix.len() > 3);
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");

    // The recorded trace: every row a complete cycle, in order.
    let rows = read_trace(&out.join("trace.csv")).expect("trace");
    let rec = &r["recorder"];
    assert_eq!(rows.len() as u64, rec["rows"].as_u64().unwrap());
    assert_eq!(
        rows.len() as u64 + rec["incomplete_cycles"].as_u64().unwrap(),
        3000,
        "rows plus incomplete cycles: {rec}"
    );
    assert!(rows.windows(2).all(|w| w[0].t_s < w[1].t_s));
    assert!(r["tracking"]["error_deg"].is_object());

    (r, rows)
}

/// The multi-process run and the lockstep simulator, replaying the run's
/// timing, follow the same trajectory: the stack is the stage structs and
/// its timing, nothing else.
///
/// The lockstep simulator applies each winch command after a constant
/// `sim.command_delay_us`, here the run's median end-to-end latency. A
/// cycle the run's trace lacks is one whose command did not come in time
/// (the drives held the previous tensions; on a shared host the clock
/// wakes late now and then and ticks the missed cycles back to back) or
/// that the recorder could not complete: the lockstep chain stalls in that
/// cycle too (`Chain::stall_cycle`: the hardware samples and integrates,
/// no stage runs, no command comes). What is left is the variation of the
/// arrival time from cycle to cycle, and the rare command that came a cycle
/// late: each changes the torque impulse of its cycle by ΔM·δ, ΔM being the
/// change of the command from one cycle to the next: large in the first few
/// hundred ms (the controller pulls the platform from 0° onto the 5° sine),
/// small once it tracks. The closed loop is contracting, so the differences
/// of the transient decay and, after it, stay of the order of the per-cycle
/// impulse differences. Measured on a 2-vCPU host stalled by its neighbours
/// (3–4.5 % of the cycles without a command): 0.06–0.15° over the whole
/// run, 0.0013–0.0028° from t = 1 s on; without the replay of the missed
/// cycles the same host's runs differ by 0.5–1.1°. The bound from t = 1 s
/// on is half the platform's largest motion in one cycle there (0.0157° on
/// the 5° sine, so 0.0079°): the same trajectory one cycle early or late,
/// a lost or doubled cycle, fails it. Over the whole run the bound is 0.5°.
///
/// A host so starved that over 20 % of the cycles are lost does not run the
/// experiment this compares: the test fails saying so (and nextest runs it
/// again, `.config/nextest.toml`).
#[test]
fn run_stack_reproduces_the_lockstep_trajectory_and_reports() {
    let root = fresh_dir("run-stack");
    let (r, rows) = run_and_check(&root.join("run"));
    let missing = r["missing_commands"].as_u64().unwrap();
    let lost_rows = 3000 - rows.len() as u64;
    assert!(
        missing <= 600 && lost_rows <= 600,
        "host too starved to compare the trajectories: {missing} cycles without a command, \
         {lost_rows} cycles not recorded (at most 600 each, 20 %)"
    );
    // The same scenario in lockstep with the run's median transport delay,
    // and the run's own missed cycles: a cycle the trace lacks had no
    // command in time (or the recorder missed it), and the lockstep chain
    // stalls there too (the drives hold, the stages run next on the newest
    // sample).
    let delay_us = r["e2e_latency_us"]["p50"].as_f64().unwrap().round() as u64;
    let run = by_cycle(&rows);
    let sets = [
        "sensors.ideal=true".to_string(),
        "run.duration_s=3".to_string(),
        format!("sim.command_delay_us={delay_us}"),
    ];
    let cfg = LaunchConfig::load(None, &sets).expect("lockstep config");
    let mut chain = Chain::new(&cfg).expect("lockstep chain");
    let mut sim_rows = Vec::with_capacity(3000);
    for k in 0..3000u64 {
        if run.contains_key(&k) {
            sim_rows.push(chain.cycle());
        } else {
            chain.stall_cycle();
        }
    }
    let sim = by_cycle(&sim_rows);
    let mut max_all = 0.0f64;
    let mut max_after_1s = 0.0f64;
    for (k, a) in &run {
        let b = sim
            .get(k)
            .unwrap_or_else(|| panic!("cycle {k} not in the sim trace"));
        let (ta, tb) = (a.actual(), b.actual());
        let d = (0..3).map(|i| (ta[i] - tb[i]).abs()).fold(0.0, f64::max);
        max_all = max_all.max(d);
        if *k >= 1000 {
            max_after_1s = max_after_1s.max(d);
        }
        // The reference is a function of the cycle alone: identical.
        let (da, db) = (a.desired(), b.desired());
        for i in 0..3 {
            assert!((da[i] - db[i]).abs() < 1e-9, "cycle {k}: reference differs");
        }
    }
    // The platform's largest motion in one cycle from t = 1 s on: what a
    // trajectory one cycle early or late differs by.
    let from_1s: Vec<_> = sim.range(1000..).collect();
    let one_cycle = from_1s
        .windows(2)
        .map(|w| (w[0], w[1]))
        .filter(|((ka, _), (kb, _))| **kb == **ka + 1)
        .map(|((_, a), (_, b))| {
            let (ta, tb) = (a.actual(), b.actual());
            (0..3).map(|i| (ta[i] - tb[i]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    let bound = 0.5 * one_cycle;
    let e_run = max_abs_tracking(&run, 1000);
    let e_sim = max_abs_tracking(&sim, 1000);
    println!(
        "delay {delay_us} µs: max |Δθ| {max_all:.4}° (whole run), {max_after_1s:.4}° (t >= 1 s, \
         bound {bound:.4}°: half of one cycle's motion); tracking error t >= 1 s: run {e_run:.4}°, \
         lockstep {e_sim:.4}°; missing commands {missing}, cycles not recorded {lost_rows}"
    );
    assert!(
        max_after_1s < bound,
        "trajectories differ by {max_after_1s}° after 1 s (bound {bound}°)"
    );
    assert!(max_all < 0.5, "trajectories differ by {max_all}°");
    assert!(
        e_run <= e_sim + bound,
        "tracking error after the transient: run {e_run}°, lockstep {e_sim}°"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A launch file that makes no sense is refused with exit code 2 and the
/// key (or the file and line) named, before any process starts: the run
/// directory is not even created.
#[test]
fn bad_launch_files_are_refused_before_anything_starts() {
    let root = fresh_dir("run-refused");
    let cases: [(&str, &str, &str); 6] = [
        ("bad-toml", "[run\nduration_s = 1\n", "bad-toml.toml"),
        ("unknown-key", "[waves]\ngian = 1.0\n", "waves.gian"),
        (
            "priority-0",
            "[processes.sensor]\npriority = 0\n",
            "processes.sensor.priority",
        ),
        (
            "priority-100",
            "[processes.estimator]\npriority = 100\n",
            "processes.estimator.priority",
        ),
        (
            "cpu-99",
            "[processes.controller]\ncpus = [99]\n",
            "processes.controller.cpus",
        ),
        (
            "deadline-2000",
            "[processes.sim-hardware]\ndeadline_us = 2000\n",
            "processes.sim-hardware.deadline_us",
        ),
    ];
    for (name, text, key) in cases {
        let file = root.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = root.join(format!("out-{name}"));
        let o = run_with_timeout(
            stillwater()
                .arg("run")
                .arg(&file)
                .args(["--duration", "1", "--out"])
                .arg(&out),
            Duration::from_secs(60),
        );
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {stderr}");
        assert!(
            stderr.contains(key),
            "{name}: `{key}` not named in: {stderr}"
        );
        assert!(!out.exists(), "{name}: the run directory was created");
    }
    // The same through --set.
    let out = root.join("out-set");
    let o = run_with_timeout(
        stillwater()
            .args(["run", "--set", "processes.allocator.priority=0", "--out"])
            .arg(&out),
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("processes.allocator.priority"), "{stderr}");
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// world-hold through the real-time stack with the embedded default's
/// realistic sensors (noisy, biased, calibrated IMUs; the paper's sea
/// state), 15 s as `stillwater run --set reference.scenario=world-hold`:
/// the camera's roll and pitch in {S} within 0.02° RMS after 3 s, with no
/// offset growing (the means of 3–7 s and of the last 4 s within 0.01°),
/// and its yaw in `lock` drifting less than 0.15°/min (the lockstep run of
/// the same seed drifts 0.092°/min; the stack's runs 0.09–0.11, the cycles
/// a host skips changing the noise each filter sees). The host's stalls (a
/// gap in the trace, a brake after it) are counted and their transients
/// left out, as everywhere (`steady::stalls`).
#[test]
fn world_hold_holds_the_horizon_and_heading_through_the_stack() {
    use stillwater_tests::steady::{judged, stalls};
    let root = fresh_dir("world-hold-stack");
    let out = root.join("run");
    let o = run_with_timeout(
        stillwater()
            .args([
                "run",
                "--duration",
                "15",
                "--set",
                "reference.scenario=world-hold",
                "--out",
            ])
            .arg(&out),
        Duration::from_secs(180),
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "exit {:?}\n{stderr}", o.status);
    let rows = read_trace(&out.join("trace.csv")).expect("trace");
    assert!(rows.len() >= 12_000, "{} rows of 15 000", rows.len());
    let st = stalls(&rows, 0.0, 15.0).unwrap_or_else(|e| panic!("{e}"));
    let kept = judged(&rows, 3.0, 15.0, &st);
    assert!(kept.len() >= 9_000, "{} rows judged of 12 000", kept.len());
    let mean = |v: &[&TraceRow], f: &dyn Fn(&TraceRow) -> f64| {
        v.iter().map(|r| f(r)).sum::<f64>() / v.len() as f64
    };
    type Axis<'a> = (&'a str, &'a dyn Fn(&TraceRow) -> f64);
    let axes: [Axis; 2] = [
        ("roll", &|r: &TraceRow| r.cam_alpha_s_deg),
        ("pitch", &|r: &TraceRow| r.cam_beta_s_deg),
    ];
    for (axis, f) in axes {
        let rms = (kept.iter().map(|r| f(r).powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
        let early: Vec<&TraceRow> = kept.iter().copied().filter(|r| r.t_s < 7.0).collect();
        let late: Vec<&TraceRow> = kept.iter().copied().filter(|r| r.t_s >= 11.0).collect();
        let (m0, m1) = (mean(&early, f), mean(&late, f));
        println!(
            "{axis}: camera rms {rms:.4}° in {{S}} after 3 s, mean {m0:.4}° (3-7 s), \
             {m1:.4}° (11-15 s); {} stalls of the host",
            st.len()
        );
        assert!(rms <= 0.02, "{axis}: rms {rms}°");
        assert!(
            m0.abs() <= 0.01 && m1.abs() <= 0.01,
            "{axis}: mean {m0}° then {m1}°"
        );
    }
    // The yaw's drift: the least-squares slope of the camera's yaw in {S}.
    let (n, mt, my) = (
        kept.len() as f64,
        mean(&kept, &|r| r.t_s),
        mean(&kept, &|r| r.cam_gamma_s_deg),
    );
    let sxy: f64 = kept
        .iter()
        .map(|r| (r.t_s - mt) * (r.cam_gamma_s_deg - my))
        .sum();
    let sxx: f64 = kept.iter().map(|r| (r.t_s - mt).powi(2)).sum();
    let per_min = sxy / sxx * 60.0;
    println!("yaw: drift {per_min:.4}°/min over {n} rows");
    assert!(per_min.abs() <= 0.15, "yaw drifts {per_min}°/min");
    let _ = std::fs::remove_dir_all(&root);
}

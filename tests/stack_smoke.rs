//! End-to-end smoke test of the process stack: the five process binaries,
//! started by hand as `stillwater run` would (the stages first, then
//! sim-hardware once every stage wrote its `.ready`), on a prefix and a run
//! directory of their own, for a 2 s scenario.
//!
//! The binaries are not built by `cargo test -p stillwater-tests`: build them
//! first with `cargo build --workspace --bins` (same profile as the tests).
//! Only this test's own children are signalled, by PID; every wait has a
//! timeout; no shared memory of the prefix is left behind.

use std::fs::File;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use stillwater_tests::{bin, fresh_dir};

const STAGES: [&str; 4] = ["sensor", "estimator", "controller", "allocator"];
const ALL: [&str; 5] = [
    "sensor",
    "estimator",
    "controller",
    "allocator",
    "sim-hardware",
];
const DEFAULT_TOML: &str = include_str!("../launch/default.toml");

/// The children of this test and their iceoryx2 prefix; any still running
/// when it ends (a failed assertion) are killed by PID and reaped, and what
/// they left in /dev/shm is removed.
struct Children(Vec<(&'static str, Child)>, String);

impl Drop for Children {
    fn drop(&mut self) {
        let mut killed = false;
        for (_, child) in &mut self.0 {
            if let Ok(None) = child.try_wait() {
                let _ = child.kill();
                let _ = child.wait();
                killed = true;
            }
        }
        if killed {
            stillwater_tests::remove_shm(&self.1);
        }
    }
}

fn start(name: &'static str, dir: &Path, launch: &Path, prefix: &str, epoch: u32) -> Child {
    let log = File::create(dir.join(format!("{name}.log"))).expect("log file");
    Command::new(bin(&format!("stillwater-{name}")))
        .arg("--launch")
        .arg(launch)
        .arg("--run-dir")
        .arg(dir)
        .arg("--prefix")
        .arg(prefix)
        .arg("--epoch")
        .arg(epoch.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start stillwater-{name}: {e}"))
}

fn wait_timeout(child: &mut Child, timeout: Duration) -> Option<ExitStatus> {
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return Some(status);
        }
        if t0.elapsed() > timeout {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn logs(dir: &Path) -> String {
    ALL.iter()
        .map(|n| {
            let text = std::fs::read_to_string(dir.join(format!("{n}.log"))).unwrap_or_default();
            format!("--- {n}.log ---\n{text}")
        })
        .collect()
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn five_processes_run_a_two_second_scenario() {
    let dir = fresh_dir("stack-smoke");
    let prefix = format!("swsmoke{}_", std::process::id());
    let old = "\nduration_s = 15.0\n";
    assert_eq!(DEFAULT_TOML.matches(old).count(), 1, "default.toml changed");
    // The five of the primary chain, started by hand: no standby chain.
    let standby = "\nstandby = true\n";
    assert_eq!(
        DEFAULT_TOML.matches(standby).count(),
        1,
        "default.toml changed"
    );
    let launch = dir.join("launch.toml");
    let text = DEFAULT_TOML
        .replace(old, "\nduration_s = 2.0\n")
        .replace(standby, "\nstandby = false\n");
    std::fs::write(&launch, text).expect("launch");

    let mut children = Children(Vec::new(), prefix.clone());
    for (i, name) in STAGES.iter().enumerate() {
        let child = start(name, &dir, &launch, &prefix, 100 + i as u32);
        children.0.push((name, child));
    }
    // Every stage ready (bounded), else fail with the logs.
    let t0 = Instant::now();
    while !STAGES
        .iter()
        .all(|n| dir.join(format!("{n}.ready")).exists())
    {
        for (name, child) in &mut children.0 {
            if let Some(status) = child.try_wait().expect("try_wait") {
                panic!(
                    "{name} exited before it was ready: {status}\n{}",
                    logs(&dir)
                );
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "stages not ready after 15 s\n{}",
            logs(&dir)
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    let mut sim = start("sim-hardware", &dir, &launch, &prefix, 200);
    let status = wait_timeout(&mut sim, Duration::from_secs(30));
    children.0.push(("sim-hardware", sim));
    let status =
        status.unwrap_or_else(|| panic!("sim-hardware still running after 30 s\n{}", logs(&dir)));
    assert!(status.success(), "sim-hardware: {status}\n{}", logs(&dir));

    // As the supervisor does: 200 ms to drain, then SIGTERM, by PID.
    std::thread::sleep(Duration::from_millis(200));
    for (name, child) in &mut children.0 {
        if *name != "sim-hardware" {
            kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM).expect("SIGTERM");
        }
    }
    for (name, child) in &mut children.0 {
        let status = wait_timeout(child, Duration::from_secs(10))
            .unwrap_or_else(|| panic!("{name} ignored SIGTERM for 10 s\n{}", logs(&dir)));
        assert!(status.success(), "{name}: {status}\n{}", logs(&dir));
    }

    for name in ALL {
        for suffix in ["ready", "rt.json", "hist.json", "counters.json"] {
            let p = dir.join(format!("{name}.{suffix}"));
            assert!(p.exists(), "{} missing\n{}", p.display(), logs(&dir));
        }
        let hist = json(&dir.join(format!("{name}.hist.json")));
        for h in ["input_age", "compute", "output_age", "period"] {
            assert!(hist.get(h).is_some(), "{name}.hist.json lacks {h}");
            assert!(dir.join(format!("{name}.{h}.hgrm")).exists());
        }
        if name != "sim-hardware" {
            // a stage's wake, before its drain: as many as its inputs
            let wake = hist["wake_age"]["count"].as_u64().unwrap_or(0);
            assert_eq!(
                Some(wake),
                hist["input_age"]["count"].as_u64(),
                "{name}.hist.json: wake_age against input_age"
            );
        }
        let counters = json(&dir.join(format!("{name}.counters.json")));
        assert!(
            counters["cycles"].as_u64().unwrap_or(0) > 0,
            "{name}: {counters}"
        );
    }
    let counters = json(&dir.join("sim-hardware.counters.json"));
    assert_eq!(counters["cycles"], 2000, "{counters}");
    let hist = json(&dir.join("sim-hardware.hist.json"));
    let e2e = hist["e2e_latency"]["count"].as_u64().unwrap_or(0);
    // Every cycle is accounted for: its command came (an e2e sample) or it
    // is counted missing. How many come in time is the host's business (a
    // stalled vCPU costs whole milliseconds; the benchmark measures it):
    // here the chain must carry most of them.
    let missing = counters["missing_commands"].as_u64().unwrap_or(u64::MAX);
    assert_eq!(
        e2e + missing,
        2000,
        "e2e_latency count {e2e}, missing {missing}: {counters}"
    );
    assert!(e2e > 1000, "e2e_latency count {e2e}: {hist}\n{counters}");
    assert!(
        hist["tick_jitter"]["count"].as_u64().unwrap_or(0) == 2000,
        "{hist}"
    );
    let allocator = json(&dir.join("allocator.counters.json"));
    assert!(
        allocator["stage"]["saturated_count"].is_u64(),
        "{allocator}"
    );

    runtime::ipc::remove_run_leftovers(&prefix).expect("cleanup");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The benchmark's chain floor: the five processes pass every cycle on by
/// futex (each relay one hop per cycle, the clock each cycle back) and
/// remove their shared file.
#[test]
fn the_chain_floor_passes_every_cycle_through_five_processes() {
    let dir = fresh_dir("chain-floor");
    let cfg = launch_config::LaunchConfig::default();
    let bin_dir = stillwater_tests::bin_dir();
    let warnings = launch_bench::baselines::run_futex_chain(
        &bin_dir.join(launch_bench::RAW_HOP_BIN),
        &dir,
        &cfg,
        500,
    )
    .expect("the chain floor runs");
    assert!(warnings.is_empty(), "{warnings:?}");
    let clock = stillwater_tests::json(&dir.join("raw-futex-clock.counters.json"));
    assert_eq!(clock["cycles"], 500, "{clock}");
    // every cycle that came back came through all four
    let back = 500 - clock["missing_commands"].as_u64().unwrap();
    assert!(back >= 450, "{clock}");
    for r in ["sensor", "estimator", "controller", "allocator"] {
        let c = stillwater_tests::json(&dir.join(format!("raw-futex-{r}.counters.json")));
        let n = c["cycles"].as_u64().unwrap();
        assert!((back..=500).contains(&n), "{r}: {c}");
        let h = stillwater_tests::json(&dir.join(format!("raw-futex-{r}.hist.json")));
        assert!(h["hop"]["count"].as_u64().unwrap() >= back, "{r}: {h}");
    }
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with("futex-chain"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

/// `stillwater bench --compare-standby --rounds 3` (short runs): the
/// stack without the standby and with it, three times each in turns
/// (A B, B A, A B), every run kept in its own directory, and the cost set
/// against the noise; nothing of the test's prefixes left in /dev/shm.
#[test]
fn the_bench_compares_the_standby_in_rounds_taken_in_turns() {
    let out = fresh_dir("bench-rounds");
    let cfg = launch_config::LaunchConfig::default();
    assert!(cfg.redundancy.standby, "the main run is the one with");
    let opts = launch_bench::BenchOpts {
        compare_standby: true,
        rounds: 3,
        ..short_bench(&out)
    };
    let r = launch_bench::run(&cfg, &opts).expect("the bench runs");
    assert_eq!(r.stack_exit_code, 0, "{:?}", r.warnings);
    let ab = &r.standby.as_ref().expect("the standby's comparison").rounds;
    let order: Vec<(u32, bool, &str)> = ab
        .runs
        .iter()
        .map(|x| (x.round, x.with, x.dir.as_str()))
        .collect();
    assert_eq!(
        order,
        [
            (1, true, "stack"),
            (1, false, "stack-no-standby"),
            (2, false, "stack-no-standby-r2"),
            (2, true, "stack-r2"),
            (3, true, "stack-r3"),
            (3, false, "stack-no-standby-r3"),
        ]
    );
    for x in &ab.runs {
        let report = stillwater_tests::json(&out.join(&x.dir).join("report.json"));
        assert_eq!(
            report["redundancy"]["standby"], x.with,
            "{}: {report}",
            x.dir
        );
        // With the standby, each chain's own commands are timed apart from
        // the served ones; the A/B compares the primary's. The standby's
        // commands do not wake the drives while the primary leads: its
        // histogram holds those the drives took within their cycle, which a
        // fast host may leave at none.
        let h = stillwater_tests::json(&out.join(&x.dir).join("sim-hardware.hist.json"));
        let n = h["e2e_primary"]["count"].as_u64();
        assert_eq!(
            n.is_some_and(|n| n > 0),
            x.with,
            "{}: e2e_primary: {h}",
            x.dir
        );
        let n = h["e2e_standby"]["count"].as_u64();
        assert_eq!(n.is_some(), x.with, "{}: e2e_standby: {h}", x.dir);
        if x.with {
            let p50 = h["e2e_primary"]["p50"].as_f64().unwrap();
            assert_eq!(x.e2e_us.map(|e| e.p50), Some(p50), "{}", x.dir);
        }
        let e2e = x.e2e_us.unwrap_or_else(|| panic!("{}: no e2e", x.dir));
        assert!(e2e.p50 > 0.0 && e2e.p99 >= e2e.p50, "{}: {e2e:?}", x.dir);
    }
    let (cost, noise) = (ab.cost_us.unwrap(), ab.noise_us.unwrap());
    assert!(noise.p50 >= 0.0 && noise.p99 >= 0.0, "{noise:?}");
    assert_eq!(
        ab.within_noise_p50,
        Some(cost.p50.abs() <= noise.p50),
        "{ab:?}"
    );
    let json = stillwater_tests::json(&out.join("bench.json"));
    assert_eq!(
        json["standby"]["rounds"]["runs"].as_array().map(Vec::len),
        Some(6)
    );
    assert_no_stack_files_left();
    let _ = std::fs::remove_dir_all(&out);
}

/// `stillwater bench --repeat 3` (short runs): the chain floor, the raw
/// chain and the stack measured three times in turns, each round's runs
/// in their own directory, the ratios of each round of its own three runs
/// and their medians over the rounds; nothing left in /dev/shm.
#[test]
fn the_bench_repeats_its_three_chains_in_turns() {
    let out = fresh_dir("bench-repeat");
    let opts = launch_bench::BenchOpts {
        repeat: 3,
        ..short_bench(&out)
    };
    let r =
        launch_bench::run(&launch_config::LaunchConfig::default(), &opts).expect("the bench runs");
    assert_eq!(r.stack_exit_code, 0, "{:?}", r.warnings);
    let x = r.repeats.as_ref().expect("the rounds");
    assert_eq!(x.rounds, 3);
    let names: Vec<(u32, &str)> = x.runs.iter().map(|g| (g.round, g.dir.as_str())).collect();
    assert_eq!(names, [(1, ""), (2, "repeat-r2"), (3, "repeat-r3")]);
    // round 1 is the main measurement
    let main = &x.runs[0];
    assert_eq!(main.e2e_us.map(|e| e.p50), r.e2e_latency_us.map(|e| e.p50));
    assert_eq!(main.overhead_ratio.map(|o| o.p50), r.overhead_ratio_p50);
    let (mut p50s, mut within) = (Vec::new(), 0);
    for g in &x.runs {
        let (e2e, raw, floor) = (
            g.e2e_us
                .unwrap_or_else(|| panic!("round {}: no stack e2e", g.round)),
            g.raw_chain_us
                .unwrap_or_else(|| panic!("round {}: no raw chain", g.round)),
            g.chain_floor_us
                .unwrap_or_else(|| panic!("round {}: no chain floor", g.round)),
        );
        let o = g.overhead_ratio.unwrap();
        assert!(
            (o.p50 - e2e.p50 / raw.p50).abs() < 1e-9,
            "round {}: {g:?}",
            g.round
        );
        let f = g.floor_ratio.unwrap();
        assert!(
            (f.p99 - e2e.p99 / floor.p99).abs() < 1e-9,
            "round {}: {g:?}",
            g.round
        );
        if g.round > 1 {
            // each round's runs are its own, with their histograms
            let d = out.join(&g.dir);
            for sub in ["chain-floor", "raw", "stack"] {
                assert!(d.join(sub).is_dir(), "{}/{sub}", g.dir);
            }
            let report = stillwater_tests::json(&d.join("stack").join("report.json"));
            assert_eq!(report["deadline_misses"].as_u64(), Some(g.deadline_misses));
        }
        within += u32::from(o.p50 <= 1.2);
        p50s.push(o.p50);
    }
    p50s.sort_by(f64::total_cmp);
    let o = x.overhead_ratio.unwrap();
    assert_eq!(o.median.p50, p50s[1]);
    assert_eq!((o.range_p50.min, o.range_p50.max), (p50s[0], p50s[2]));
    assert_eq!(x.rounds_overhead_p50_within_1_2x, within);
    let json = stillwater_tests::json(&out.join("bench.json"));
    assert_eq!(json["repeats"]["runs"].as_array().map(Vec::len), Some(3));
    assert_loans_ahead(&out);
    assert_no_stack_files_left();
    let _ = std::fs::remove_dir_all(&out);
}

/// The default launch file's stages warm up before each sample, and in
/// the warm-up's wake loan their next output: in the stack and in the raw
/// chain alike, most publishes went out in a sample loaned ahead, and so
/// did the clocks' `hw/raw` after the first cycle (never more than were
/// published).
fn assert_loans_ahead(out: &std::path::Path) {
    let count = |file: std::path::PathBuf, key: &str| {
        let c = stillwater_tests::json(&file);
        let n = c[key]
            .as_u64()
            .unwrap_or_else(|| panic!("{file:?}: no {key}: {c}"));
        (n, c["cycles"].as_u64().unwrap_or(0), c)
    };
    for stage in ["sensor", "estimator", "controller", "allocator"] {
        for file in [
            out.join("stack").join(format!("{stage}.counters.json")),
            out.join("raw").join(format!("raw-{stage}.counters.json")),
        ] {
            let (n, cycles, c) = count(file, "preloaned_publishes");
            assert!(
                n > cycles / 2 && n <= cycles,
                "{stage}: {n} of {cycles}: {c}"
            );
        }
    }
    for file in [
        out.join("stack").join("sim-hardware.counters.json"),
        out.join("raw").join("raw-clock.counters.json"),
    ] {
        let (n, cycles, c) = count(file, "raw_preloaned");
        assert!(n + 1 >= cycles && n < cycles, "{n} of {cycles}: {c}");
    }
}

/// Nothing of this test process's stacks (prefix `sw{pid}_`) is left in
/// /dev/shm.
fn assert_no_stack_files_left() {
    let stem = format!("sw{}_", std::process::id());
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&stem))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

/// A bench of 1 000-cycle runs into `out` with the test's binaries, the
/// launch file's placement, nothing compared and nothing repeated.
fn short_bench(out: &std::path::Path) -> launch_bench::BenchOpts {
    launch_bench::BenchOpts {
        cycles: 1000,
        placement: launch_bench::Placement::Auto,
        no_rt: false,
        out: out.to_path_buf(),
        bin_dir: Some(stillwater_tests::bin_dir()),
        compare_recording: false,
        compare_standby: false,
        rounds: 1,
        repeat: 1,
    }
}

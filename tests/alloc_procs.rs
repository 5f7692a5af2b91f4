//! Every process of the real-time stack allocates nothing per cycle after
//! warm-up, except what iceoryx2 0.10 itself does on every publish and when
//! a port appears.
//!
//! The stack runs ~3 s (`stillwater run` machinery); each process counts its
//! heap allocations after cycle `runtime::alloc_count::WARMUP_CYCLES` with
//! the counting global allocator (`runtime::count_allocations!()` in every
//! main) and reports them in `NAME.counters.json`:
//!
//! - `allocations_outside_iceoryx2` must be 0: nothing of stillwater's own
//!   per-cycle path (stages, validation, histograms, the wait, the drain,
//!   notify, stats) allocates, in a quiet run or through a failover and a
//!   restart;
//! - `allocations_in_iceoryx2_loan`: iceoryx2 0.10's `Publisher::loan_uninit`
//!   allocates one 48-byte `Rc` per sample (`SampleMutUninit::new`) and frees
//!   it at `send`; no public API of 0.10 avoids it. It is bounded here by the
//!   samples the process published (one per output per cycle, plus the
//!   10 Hz stats and status);
//! - `allocations_in_iceoryx2_connect`: iceoryx2 connecting a port to the
//!   ports that appeared since (a restarted process's): none in a quiet run,
//!   whose processes all start before the clock.
//!
//! Each process runs with `STILLWATER_TRACE_ALLOCATIONS=1`: one that
//! allocates names where, in `first_allocation_outside_iceoryx2`.
//!
//! Needs the release binaries (`cargo build --release --workspace --bins`),
//! or `STILLWATER_BIN_DIR`.

use std::path::Path;

use launch_config::LaunchConfig;
use launch_supervisor::{run, RunOpts};
use stillwater_tests::{bin_dir, fresh_dir};

/// The stack's processes, with the samples each publishes per cycle
/// (sim-hardware: hw/raw, hw/truth and hw/state).
const PROCESSES: [(&str, u64); 9] = [
    ("sim-hardware", 3),
    ("sensor", 1),
    ("estimator", 1),
    ("controller", 1),
    ("allocator", 1),
    ("sensor-b", 1),
    ("estimator-b", 1),
    ("controller-b", 1),
    ("allocator-b", 1),
];

/// Runs the stack of the embedded launch file with `sets` and the `--fault`
/// texts `faults`, into a fresh directory, with the allocations' call
/// stacks traced.
fn run_traced(
    name: &str,
    sets: &[&str],
    faults: &[&str],
) -> (std::path::PathBuf, launch_report::report::Report) {
    // The stack's processes inherit it; no other test of this binary runs
    // without it.
    std::env::set_var(runtime::alloc_count::TRACE_ENV, "1");
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let mut cfg = LaunchConfig::load(None, &sets).unwrap();
    let faults: Vec<String> = faults.iter().map(|s| s.to_string()).collect();
    launch_config::faults::add_cli(&mut cfg, &faults, true).unwrap();
    let dir = fresh_dir(name);
    let o = run(
        &cfg,
        &RunOpts {
            out: dir.clone(),
            bin_dir: Some(bin_dir()),
            plots: false,
        },
    )
    .expect("the stack runs");
    assert_eq!(o.exit_code, 0, "stack failed: {:?}", o.report.warnings);
    (dir, o.report)
}

fn counters(dir: &Path, name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join(format!("{name}.counters.json")))
        .unwrap_or_else(|e| panic!("{name}.counters.json: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn count(c: &serde_json::Value, key: &str) -> u64 {
    c[key]
        .as_u64()
        .unwrap_or_else(|| panic!("no {key} in the counters: {c}"))
}

/// Asserts that `name` (publishing `outputs` samples per cycle), whose
/// counters are `c`, allocated nothing of its own after warm-up, and that
/// its loans are bounded.
fn assert_only_iceoryx2_allocates(name: &str, c: &serde_json::Value, outputs: u64) {
    assert_eq!(c["allocation_counting"], "counted", "{name}: {c}");
    let cycles = count(c, "cycles");
    let outside = count(c, "allocations_outside_iceoryx2");
    let loans = count(c, "allocations_in_iceoryx2_loan");
    assert_eq!(
        outside, 0,
        "{name}: {outside} allocations after warm-up outside iceoryx2: {c}"
    );
    // stats and the controller's op/status at 10 Hz: one more sample each
    // per 100 cycles.
    let bound = outputs * cycles + 2 * (cycles / 100) + 4;
    assert!(
        loans <= bound,
        "{name}: {loans} loan allocations > {bound}: {c}"
    );
}

#[test]
fn no_process_allocates_per_cycle_after_warm_up() {
    let (dir, report) = run_traced("alloc-procs", &["run.duration_s=3.0"], &[]);
    // A stall of the chain's CPU below the clock's priority looks like a
    // hung stage and is restarted (a shared host does it): its neighbours
    // then connect to its new ports, as in the failover test below.
    let restarted = report.restarts.values().sum::<u32>() > 0;
    for (name, outputs) in PROCESSES {
        let c = counters(&dir, name);
        if restarted && c["allocation_counting"] == "warm-up-not-reached" {
            continue; // the restarted stage, short of its own warm-up
        }
        assert_only_iceoryx2_allocates(name, &c, outputs);
        if !restarted {
            // every process started before the clock: nothing to connect
            // to after warm-up
            assert_eq!(
                count(&c, "allocations_in_iceoryx2_connect"),
                0,
                "{name}: connections made after warm-up in a quiet run: {c}"
            );
        }
    }
    if restarted {
        eprintln!(
            "the host stalled the chain into a restart ({:?}): connections not checked",
            report.restarts
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failover_and_a_restart_allocate_only_iceoryx2_connections() {
    // The primary estimator stopped at 2 s: found hung, killed and
    // restarted, while the standby chain serves and the primary controller
    // tracks its twin (the first reads of the twin's torque after warm-up).
    let (dir, _) = run_traced(
        "alloc-failover",
        &["run.duration_s=3.5"],
        &["stop estimator @2s for 100ms"],
    );
    let sup: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("supervisor.json")).unwrap())
            .unwrap();
    let mut connected = 0;
    for (name, outputs) in PROCESSES {
        let c = counters(&dir, name);
        if c["allocation_counting"] != "counted" {
            // a restarted process short of its own warm-up
            assert_eq!(
                c["allocation_counting"], "warm-up-not-reached",
                "{name}: {c}"
            );
            continue;
        }
        assert_only_iceoryx2_allocates(name, &c, outputs);
        connected += count(&c, "allocations_in_iceoryx2_connect");
    }
    let ctl = counters(&dir, "controller");
    assert!(
        count(&ctl["stage"], "tracking_cycles") > 0,
        "the primary controller never tracked its twin: {ctl}\n{sup}"
    );
    // the restarted estimator's ports were connected to by its neighbours
    assert!(connected > 0, "no connection after the restart: {sup}");
    let _ = std::fs::remove_dir_all(&dir);
}

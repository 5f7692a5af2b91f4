//! Every process of the real-time stack allocates nothing per cycle after
//! warm-up, except what iceoryx2 0.10 itself does on every publish.
//!
//! The stack runs ~3 s (`stillwater run` machinery); each process counts its
//! heap allocations after cycle `runtime::alloc_count::WARMUP_CYCLES` with
//! the counting global allocator (`runtime::count_allocations!()` in every
//! main) and reports them in `NAME.counters.json`:
//!
//! - `allocations_outside_iceoryx2_loan` must be 0: nothing of stillwater's
//!   own per-cycle path (stages, validation, histograms, the wait, the
//!   drain, notify, stats) allocates;
//! - `allocations_in_iceoryx2_loan`: iceoryx2 0.10's `Publisher::loan_uninit`
//!   allocates one 48-byte `Rc` per sample (`SampleMutUninit::new`) and frees
//!   it at `send`; no public API of 0.10 avoids it. It is bounded here by the
//!   samples the process published (one per output per cycle, plus the
//!   10 Hz stats).
//!
//! Needs the release binaries (`cargo build --release --workspace --bins`),
//! or `STILLWATER_BIN_DIR`.

use launch_config::LaunchConfig;
use launch_supervisor::{run, RunOpts};
use stillwater_tests::{bin_dir, fresh_dir};

#[test]
fn no_process_allocates_per_cycle_after_warm_up() {
    let cfg = LaunchConfig::load(None, &["run.duration_s=3.0".to_string()]).unwrap();
    let dir = fresh_dir("alloc-procs");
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
    // outputs per cycle: sim-hardware publishes hw/raw, hw/truth and hw/state.
    for (name, outputs) in [
        ("sim-hardware", 3u64),
        ("sensor", 1),
        ("estimator", 1),
        ("controller", 1),
        ("allocator", 1),
    ] {
        let text = std::fs::read_to_string(dir.join(format!("{name}.counters.json")))
            .unwrap_or_else(|e| panic!("{name}.counters.json: {e}"));
        let c: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(c["allocation_counting"], "counted", "{name}: {c}");
        let cycles = c["cycles"].as_u64().unwrap();
        let outside = c["allocations_outside_iceoryx2_loan"].as_u64().unwrap();
        let loans = c["allocations_in_iceoryx2_loan"].as_u64().unwrap();
        assert_eq!(
            outside, 0,
            "{name}: {outside} allocations after warm-up outside iceoryx2's loan: {c}"
        );
        // stats at 10 Hz: one more sample per 100 cycles.
        let bound = outputs * cycles + cycles / 100 + 2;
        assert!(
            loans <= bound,
            "{name}: {loans} loan allocations > {bound}: {c}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

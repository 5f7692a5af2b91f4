//! The hot path allocates nothing: a counting global allocator shows zero
//! heap allocations per cycle of the five stages after warm-up, in the
//! lockstep chain (the same stage structs the processes step).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use launch_config::LaunchConfig;
use launch_lockstep::Chain;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY of the trait contract: every call is forwarded to the system
// allocator unchanged; the wrapper only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

fn check(sets: &[&str]) {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let cfg = LaunchConfig::load(None, &sets).unwrap();
    let mut chain = Chain::new(&cfg).unwrap();
    for _ in 0..200 {
        chain.cycle();
    }
    let mut rows = 0u64;
    let n = allocations_during(|| {
        for _ in 0..2000 {
            std::hint::black_box(chain.cycle());
            rows += 1;
        }
    });
    assert_eq!(rows, 2000);
    assert_eq!(n, 0, "{n} heap allocations in 2000 cycles with {sets:?}");
}

#[test]
fn the_five_stages_allocate_nothing_per_cycle() {
    // the counter itself works
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
    check(&[]);
    check(&["controller.kind=gftsmc", "allocator.method=eq52"]);
    check(&[
        "controller.kind=smc",
        "sensors.ideal=true",
        "reference.scenario=world-hold",
    ]);
    check(&["reference.scenario=step", "reference.shaping=min-jerk"]);
}

//! A counting global allocator: proves that a process's per-cycle path
//! allocates nothing after warm-up.
//!
//! Each process binary installs it with one line at the top level of its
//! `main.rs`:
//!
//! ```ignore
//! runtime::count_allocations!();
//! ```
//!
//! Every allocation is forwarded to the system allocator unchanged; the
//! wrapper only counts. Counting starts by itself once the process has seen
//! [`WARMUP_CYCLES`] cycles ([`note_cycle`], called by
//! [`crate::timing::StageTimers::record_arrival`], i.e. once per input
//! arrival of a stage and once per tick of sim-hardware) and stops for good
//! at [`freeze`] (called when the process starts writing its outputs:
//! histograms and counters, which allocate). [`annotate`] adds the result to
//! `NAME.counters.json`:
//!
//! - `allocations_after_warmup`: allocations (`alloc`, `alloc_zeroed`,
//!   `realloc`) between cycle [`WARMUP_CYCLES`] and the end of the loop;
//! - `allocated_bytes_after_warmup`: the bytes they asked for;
//! - `allocation_counting`: `"counted"`, `"not-installed"` (a binary
//!   without the allocator) or `"warm-up-not-reached"` (fewer cycles).
//!
//! The counter is process-wide (all threads); the stack's processes run
//! their loop in their main thread and spawn no others.

// `GlobalAlloc` is an unsafe trait: this module is the one place of the
// runtime (besides `rt`) that needs `unsafe`, and only to forward calls.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Cycles of warm-up before counting starts.
pub const WARMUP_CYCLES: u64 = 1000;

static INSTALLED: AtomicBool = AtomicBool::new(false);
static COUNTING: AtomicBool = AtomicBool::new(false);
static FROZEN: AtomicBool = AtomicBool::new(false);
static STARTED: AtomicBool = AtomicBool::new(false);
static CYCLES: AtomicU64 = AtomicU64::new(0);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);
static LOAN_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Inside [`in_iceoryx2_loan`] on this thread.
    static IN_LOAN: Cell<bool> = const { Cell::new(false) };
}

/// The counting allocator (install it with [`crate::count_allocations!`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

impl CountingAllocator {
    #[inline]
    fn count(size: usize) {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            BYTES.fetch_add(size as u64, Ordering::Relaxed);
            if IN_LOAN.try_with(Cell::get).unwrap_or(false) {
                LOAN_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

// SAFETY: every method forwards its arguments unchanged to the system
// allocator, which upholds the `GlobalAlloc` contract; the wrapper only
// touches atomics (which never allocate).
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        Self::count(layout.size());
        // SAFETY: the caller's contract is passed on as it is.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        Self::count(layout.size());
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        Self::count(new_size);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Installs [`CountingAllocator`] as the `#[global_allocator]` of the
/// binary; one line at the top level of a process's `main.rs`.
#[macro_export]
macro_rules! count_allocations {
    () => {
        #[global_allocator]
        static STILLWATER_COUNTING_ALLOCATOR: $crate::alloc_count::CountingAllocator =
            $crate::alloc_count::CountingAllocator;
    };
}

/// True if this binary's global allocator is the [`CountingAllocator`]
/// (probed at the first [`note_cycle`] by allocating one byte with counting
/// forced on).
pub fn is_installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

fn probe() {
    // Only before counting started: make one allocation with counting on
    // and see whether the counter moved.
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.store(true, Ordering::Relaxed);
    drop(std::hint::black_box(Box::new(0u8)));
    COUNTING.store(false, Ordering::Relaxed);
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    if after > before {
        INSTALLED.store(true, Ordering::Relaxed);
        ALLOCATIONS.store(before, Ordering::Relaxed);
        BYTES.store(0, Ordering::Relaxed);
    }
}

/// Counts one cycle; counting starts after [`WARMUP_CYCLES`] of them.
/// Never allocates (except once, at the first cycle, a one-byte probe).
#[inline]
pub fn note_cycle() {
    let n = CYCLES.fetch_add(1, Ordering::Relaxed) + 1;
    if n == 1 {
        probe();
    }
    if n == WARMUP_CYCLES && !FROZEN.load(Ordering::Relaxed) {
        ALLOCATIONS.store(0, Ordering::Relaxed);
        BYTES.store(0, Ordering::Relaxed);
        LOAN_ALLOCATIONS.store(0, Ordering::Relaxed);
        STARTED.store(true, Ordering::Relaxed);
        COUNTING.store(true, Ordering::SeqCst);
    }
}

/// Runs `f` (an iceoryx2 `Publisher::loan_uninit`) and attributes the
/// allocations it makes to `allocations_in_iceoryx2_loan`: iceoryx2 0.10
/// allocates one `Rc` (48 B, `ChunkMutInnerSharedState`,
/// `SampleMutUninit::new`) per loan and frees it when the sample is sent;
/// no public API avoids it. They are still counted in
/// `allocations_after_warmup`.
#[inline]
pub fn in_iceoryx2_loan<R>(f: impl FnOnce() -> R) -> R {
    let _ = IN_LOAN.try_with(|c| c.set(true));
    let r = f();
    let _ = IN_LOAN.try_with(|c| c.set(false));
    r
}

/// Stops counting for good (the loop ended; what follows allocates).
pub fn freeze() {
    COUNTING.store(false, Ordering::SeqCst);
    FROZEN.store(true, Ordering::SeqCst);
}

/// What was counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct AllocReport {
    /// `"counted"`, `"not-installed"` or `"warm-up-not-reached"`.
    pub allocation_counting: &'static str,
    /// Allocations after warm-up (0 unless counted).
    pub allocations_after_warmup: u64,
    /// Bytes those allocations asked for.
    pub allocated_bytes_after_warmup: u64,
    /// Of `allocations_after_warmup`, those made inside iceoryx2's
    /// `loan_uninit` ([`in_iceoryx2_loan`]): one per sample published.
    pub allocations_in_iceoryx2_loan: u64,
    /// `allocations_after_warmup - allocations_in_iceoryx2_loan`: those of
    /// stillwater's own code and of every other iceoryx2 call.
    pub allocations_outside_iceoryx2_loan: u64,
    /// Cycles seen in all.
    pub cycles_seen: u64,
    /// [`WARMUP_CYCLES`].
    pub warmup_cycles: u64,
}

/// The result so far.
pub fn report() -> AllocReport {
    let status = if !is_installed() {
        "not-installed"
    } else if !STARTED.load(Ordering::Relaxed) {
        "warm-up-not-reached"
    } else {
        "counted"
    };
    let total = ALLOCATIONS.load(Ordering::Relaxed);
    let loans = LOAN_ALLOCATIONS.load(Ordering::Relaxed);
    AllocReport {
        allocation_counting: status,
        allocations_after_warmup: total,
        allocated_bytes_after_warmup: BYTES.load(Ordering::Relaxed),
        allocations_in_iceoryx2_loan: loans,
        allocations_outside_iceoryx2_loan: total.saturating_sub(loans),
        cycles_seen: CYCLES.load(Ordering::Relaxed),
        warmup_cycles: WARMUP_CYCLES,
    }
}

/// Freezes the count and adds [`report`]'s fields to a JSON object (e.g. a
/// process's counters); anything else is left as it is.
pub fn annotate(value: &mut serde_json::Value) {
    freeze();
    let r = report();
    if let (Some(obj), Ok(serde_json::Value::Object(add))) =
        (value.as_object_mut(), serde_json::to_value(r))
    {
        for (k, v) in add {
            obj.insert(k, v);
        }
    }
}

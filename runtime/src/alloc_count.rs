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
//!   without the allocator) or `"warm-up-not-reached"` (fewer cycles);
//! - of those, `allocations_in_iceoryx2_loan` ([`in_iceoryx2_loan`]: one
//!   per sample published), `allocations_in_iceoryx2_connect`
//!   ([`in_iceoryx2_connect`]: a port's connections to ports that appeared
//!   since, e.g. a restarted neighbour's) and `allocations_outside_iceoryx2`,
//!   all the others: those of stillwater's own code, which must be none.
//!
//! The counter is process-wide (all threads); the stack's processes run
//! their loop in their main thread and spawn no others.
//!
//! With `STILLWATER_TRACE_ALLOCATIONS=1` in its environment (read once, at
//! the first cycle) a process also captures the call stack of its first
//! counted allocation outside iceoryx2's loan and connect, and [`annotate`]
//! adds it as `first_allocation_outside_iceoryx2` (the frames from the
//! allocator's caller down to `main`): where the per-cycle path allocated,
//! in the counters that say it did. Off by default: the capture unwinds
//! the stack inside the allocator, a pause a real-time process should take
//! only when asked to.

// `GlobalAlloc` is an unsafe trait: this module is the one place of the
// runtime (besides `rt`) that needs `unsafe`, and only to forward calls.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::backtrace::Backtrace;
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::OnceLock;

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
static CONNECT_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
/// `STILLWATER_TRACE_ALLOCATIONS` was set: capture the first allocation's
/// call stack.
static TRACE: AtomicBool = AtomicBool::new(false);
/// The first counted allocation outside iceoryx2 was claimed for capture.
static TRACE_CLAIMED: AtomicBool = AtomicBool::new(false);
/// Its call stack (unresolved until [`annotate`]).
static FIRST_OWN: OnceLock<Backtrace> = OnceLock::new();

/// The environment variable that turns the capture on (`1`).
pub const TRACE_ENV: &str = "STILLWATER_TRACE_ALLOCATIONS";

thread_local! {
    /// Inside [`in_iceoryx2_loan`] or [`in_iceoryx2_connect`] on this
    /// thread.
    static SCOPE: Cell<Scope> = const { Cell::new(Scope::Own) };
    /// Capturing a call stack on this thread: its own allocations are
    /// neither counted nor captured.
    static IN_CAPTURE: Cell<bool> = const { Cell::new(false) };
}

/// The counting allocator (install it with [`crate::count_allocations!`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

impl CountingAllocator {
    #[inline]
    fn count(size: usize) {
        if !COUNTING.load(Ordering::Relaxed) || IN_CAPTURE.try_with(Cell::get).unwrap_or(true) {
            return;
        }
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(size as u64, Ordering::Relaxed);
        match SCOPE.try_with(Cell::get).unwrap_or(Scope::Own) {
            Scope::Loan => {
                LOAN_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            }
            Scope::Connect => {
                CONNECT_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            }
            Scope::Own => {
                if TRACE.load(Ordering::Relaxed) && !TRACE_CLAIMED.swap(true, Ordering::Relaxed) {
                    Self::capture();
                }
            }
        }
    }

    /// The call stack of this allocation, kept for [`annotate`]; the
    /// capture's own allocations pass through uncounted.
    #[cold]
    #[inline(never)]
    fn capture() {
        if IN_CAPTURE.try_with(|c| c.set(true)).is_err() {
            return;
        }
        let _ = FIRST_OWN.set(Backtrace::force_capture());
        let _ = IN_CAPTURE.try_with(|c| c.set(false));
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
    // Read before the probe, set after it (its allocation is no finding).
    let trace = std::env::var_os(TRACE_ENV).is_some_and(|v| v == "1");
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
    TRACE.store(trace, Ordering::Relaxed);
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
        CONNECT_ALLOCATIONS.store(0, Ordering::Relaxed);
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
    in_scope(Scope::Loan, f)
}

/// Runs `f` (an iceoryx2 port's `update_connections`) and attributes the
/// allocations it makes to `allocations_in_iceoryx2_connect`: iceoryx2
/// connects a port to the ports that appeared since its last call (a
/// started or restarted process's; a monitor's), mapping their segments
/// and sizing its tables. Nothing to do, nothing allocated, when none did.
#[inline]
pub fn in_iceoryx2_connect<R>(f: impl FnOnce() -> R) -> R {
    in_scope(Scope::Connect, f)
}

/// Whose allocations these are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scope {
    /// stillwater's own code (and what it calls besides the two below).
    Own,
    /// iceoryx2's `loan_uninit`.
    Loan,
    /// iceoryx2's `update_connections`.
    Connect,
}

#[inline]
fn in_scope<R>(scope: Scope, f: impl FnOnce() -> R) -> R {
    let before = SCOPE.try_with(|c| c.replace(scope)).unwrap_or(Scope::Own);
    let r = f();
    let _ = SCOPE.try_with(|c| c.set(before));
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
    /// Those made inside iceoryx2's `update_connections`
    /// ([`in_iceoryx2_connect`]): connections to ports that appeared.
    pub allocations_in_iceoryx2_connect: u64,
    /// The others: those of stillwater's own code and of every other
    /// iceoryx2 call.
    pub allocations_outside_iceoryx2: u64,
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
    let connects = CONNECT_ALLOCATIONS.load(Ordering::Relaxed);
    AllocReport {
        allocation_counting: status,
        allocations_after_warmup: total,
        allocated_bytes_after_warmup: BYTES.load(Ordering::Relaxed),
        allocations_in_iceoryx2_loan: loans,
        allocations_in_iceoryx2_connect: connects,
        allocations_outside_iceoryx2: total.saturating_sub(loans + connects),
        cycles_seen: CYCLES.load(Ordering::Relaxed),
        warmup_cycles: WARMUP_CYCLES,
    }
}

/// Freezes the count and adds [`report`]'s fields to a JSON object (e.g. a
/// process's counters), and the first allocation's call stack when it was
/// captured; anything else is left as it is.
pub fn annotate(value: &mut serde_json::Value) {
    freeze();
    let r = report();
    let Some(obj) = value.as_object_mut() else {
        return;
    };
    if let Ok(serde_json::Value::Object(add)) = serde_json::to_value(r) {
        for (k, v) in add {
            obj.insert(k, v);
        }
    }
    if let Some(bt) = FIRST_OWN.get() {
        obj.insert(
            "first_allocation_outside_iceoryx2".into(),
            below_the_allocator(&bt.to_string()).into(),
        );
    }
}

/// The frames of a resolved backtrace from the allocator's caller on (the
/// capture's and the allocator's own frames left out), one line each:
/// `function (file:line)`, at most 40.
fn below_the_allocator(bt: &str) -> Vec<String> {
    let mut frames: Vec<String> = Vec::new();
    let mut lines = bt.lines().map(str::trim).peekable();
    while let Some(line) = lines.next() {
        // "N: function" then, optionally, "at file:line"
        let Some((num, func)) = line.split_once(": ") else {
            continue;
        };
        if num.parse::<u32>().is_err() {
            continue;
        }
        let at = lines
            .peek()
            .and_then(|l| l.strip_prefix("at "))
            .map(str::to_string);
        if at.is_some() {
            lines.next();
        }
        frames.push(match at {
            Some(at) => format!("{func} ({at})"),
            None => func.to_string(),
        });
    }
    let skip = frames
        .iter()
        .rposition(|f| {
            f.contains("alloc_count") || f.contains("__rust_alloc") || f.contains("__rdl_alloc")
        })
        .map_or(0, |i| i + 1);
    frames.into_iter().skip(skip).take(40).collect()
}

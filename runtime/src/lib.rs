//! Shared process runtime of stillwater.
//!
//! Everything a process main needs around its pure stage struct, and nothing
//! of control theory:
//!
//! - [`rt`]: real-time setup (SCHED_FIFO priority, CPU affinity, mlockall,
//!   stack pre-faulting) with a report of what actually took effect;
//! - [`ipc`]: an iceoryx2 node with a per-run prefix, and typed
//!   [`ipc::Output`] / [`ipc::Input`] ports (publish-subscribe plus event);
//! - [`cycle`]: the loop that wakes on a stage's input, flags a silent
//!   input and ticks housekeeping;
//! - [`timing`]: HdrHistogram stage timers and their `.hgrm` / JSON output;
//! - [`stats`]: the 10 Hz `diag/stats` publisher;
//! - [`shutdown`]: SIGINT / SIGTERM handling;
//! - [`clock`]: CLOCK_MONOTONIC nanoseconds, the clock of every header.
//!
//! A typical main: [`rt::apply`], [`ipc::IpcNode::new`], create ports, then
//! [`cycle::run_loop`] with a closure that drains inputs, steps the stage,
//! publishes and records timing; at the end [`timing::StageTimers::write_histograms`].
//!
//! The process mains need none of that by hand:
//! - [`process`]: the command line of the process contract, the launch
//!   file, the run-directory files, exit codes, [`process::process_main`];
//! - [`stage`]: [`stage::run_stage`], a whole downstream stage process
//!   around its `step`;
//! - [`tick`]: [`tick::run_hardware`], the whole hardware process around its
//!   implementation of the hardware seam
//!   ([`shared_types::hardware::Hardware`]), and the tick loop itself.
//!
//! Which processes exist, what they read and write and how they are placed
//! by default is the topology table, [`shared_types::topology`].

#![warn(missing_docs)]
// `unsafe` is allowed in exactly two functions of `rt` (mlockall, a
// multi-CPU sched_setaffinity), in `ipc::alarm` (the per-thread POSIX timer
// and its signal handler) and in `alloc_count`'s `GlobalAlloc` impl
// (forwarding to the system allocator), each with its SAFETY argument.
#![deny(unsafe_code)]

pub mod alloc_count;
pub mod clock;
pub mod cycle;
pub mod ipc;
pub mod machine;
pub mod parent;
pub mod process;
pub mod rt;
pub mod shutdown;
pub mod stage;
pub mod stats;
pub mod tick;
pub mod timing;

pub use cycle::{run_loop, Control, LoopExit, LoopSettings, WakeReason};
pub use ipc::{Input, InputCounters, IpcError, IpcNode, Output, Served, Waited};
pub use rt::{RtReport, RtSettings};
pub use stats::{Counters, StatsPublisher};
pub use timing::{HistId, StageTimers, Summary};

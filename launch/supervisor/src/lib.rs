//! `stillwater run`: start the process stack, let it run the scenario, stop
//! it, merge what the processes left into `report.json`, and clean up.
//!
//! The order (see `docs/process-contract.md`):
//! 1. the launch configuration is loaded and validated completely by the
//!    caller before anything starts (a refused key: exit 2, nothing run);
//! 2. the run directory, its `launch.toml` (the effective config), a fresh
//!    iceoryx2 prefix `sw<pid>_<hex>_`; leftovers of that prefix, and of
//!    older `sw…` prefixes whose supervisor is dead, are removed;
//! 3. recorder, sensor, estimator, controller, allocator are started one
//!    after the other, each waited for until it writes `NAME.ready`
//!    ([`READY_TIMEOUT`]); then sim-hardware, which ends by itself after
//!    `run.duration_s` (bounded by [`HW_EXTRA_TIMEOUT`] more);
//! 4. [`DRAIN_GRACE`] later the others get SIGTERM (by pid), each is waited
//!    for [`TERM_TIMEOUT`], then SIGKILLed; SIGINT/SIGTERM to the supervisor
//!    stops everything the same way, and the report is still written;
//! 5. report, table, plots, removal of the prefix's iceoryx2 resources and
//!    a check that `/dev/shm` holds nothing of it any more.
//!
//! The children run in a process group of their own (a Ctrl-C reaches the
//! supervisor only, which then stops them in order) and die with the
//! supervisor (`runtime::parent::die_with_parent`, armed by every process
//! main; the supervisor passes its pid in `STILLWATER_SUPERVISOR_PID` and
//! spawns from its main thread). Their stdout and stderr go to
//! `DIR/NAME.log`.

//!
//! The crate, one concern a file:
//! - [`run`]: [`run::run`], the whole run, phase by phase;
//! - [`children`]: starting, watching and stopping child processes by pid
//!   (also what `stillwater bench` starts its processes with);
//! - [`watchdog`]: death and hang detection, bounded restarts, the fault
//!   plan's injections, outages;
//! - [`inject`]: `stillwater inject`;
//! - [`shm`]: iceoryx2 prefixes and `/dev/shm` hygiene;
//! - [`registry`]: the registry of running supervisors;
//! - [`logs`]: warnings in the processes' logs.

use std::time::Duration;

pub mod children;
pub mod inject;
pub mod intervals;
pub mod logfile;
pub mod logs;
pub mod operator;
pub mod registry;
pub mod run;
pub mod shm;
pub mod watchdog;

pub use inject::inject;
pub use logs::warning_lines;
pub use registry::{newest_registered_run, RUNS_REGISTRY};
pub use run::{bin_dir, run, RunOpts, RunOutcome, BIN_DIR_ENV};
pub use shm::{
    cleanup_orphaned_prefixes, new_prefix, parse_prefix, shm_files_with_prefix, PREFIX_STEM,
};

/// How long a process may take to write its `.ready`.
pub const READY_TIMEOUT: Duration = Duration::from_secs(10);
/// sim-hardware may run this much longer than `run.duration_s` (it waits
/// up to 5 s for the chain to connect, then ticks the scenario).
pub const HW_EXTRA_TIMEOUT: Duration = Duration::from_secs(30);
/// After sim-hardware ended: time for the others to drain before SIGTERM.
pub const DRAIN_GRACE: Duration = Duration::from_millis(200);
/// How long each process may take to exit after SIGTERM before SIGKILL.
pub const TERM_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the supervisor looks at its children while they start and
/// stop.
pub const POLL: Duration = Duration::from_millis(10);
/// How often the supervisor looks at a running stack: its children, their
/// heartbeats and the chain's services (the hang detection by output lag
/// needs a look every millisecond to find a hang within `lag_ms`).
pub const WATCH_POLL: Duration = Duration::from_millis(1);

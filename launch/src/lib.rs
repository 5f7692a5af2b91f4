//! The `stillwater` command as a library: launch files, the lockstep
//! simulator, traces, metrics, plots and the command-line front end.

pub mod bench;
pub mod cli;
pub mod config;
pub mod faults;
pub mod metrics;
pub mod overlay;
pub mod plots;
pub mod progress;
pub mod record;
pub mod recorder;
pub mod report;
pub mod sim;
pub mod supervisor;
pub mod trace;

//! What a run of stillwater leaves, read back and put into figures: the
//! tracking metrics of a trace ([`metrics`]), the figures of each fault
//! ([`faults`]), `report.json` merged from a run directory with its table
//! ([`report`]), and the SVG plots ([`plots`]); the rows they are made
//! of come from the run's recording ([`rows`]); how the binaries were
//! built ([`build`]).

pub mod build;
pub mod faults;
pub mod metrics;
pub mod plots;
pub mod report;
pub mod rows;

//! The stillwater command library.

pub mod metrics;
pub mod overlay;
pub mod plots;
pub mod progress;
pub mod trace;

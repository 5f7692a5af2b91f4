//! The wire contract of stillwater.
//!
//! Every sample that crosses a process boundary is one of the fixed-size,
//! `#[repr(C)]`, `Copy` types of this crate. Each begins with the common
//! [`Header`]. The lockstep simulator passes the very same types between the
//! very same stage structs, so the two paths cannot drift apart.
//!
//! Units are SI and radians throughout. Vectors carry the frame they are
//! expressed in in their name: `_p` for the platform frame {P}, `_o` for the
//! catamaran frame {O}, `_s` for the inertial frame {S}.
//!
//! Beside the samples: [`topology`], the one table of the stack's processes
//! and their services, and [`hardware`], the seam between the control stack
//! and the winch drives and IMUs. iceoryx2's `ZeroCopySend` is derived on
//! every sample only with the `ipc` feature (the processes turn it on through
//! `runtime`), so a stage library never links iceoryx2.

pub mod flags;
pub mod hardware;
pub mod operator;
pub mod samples;
pub mod services;
pub mod topology;
pub mod validate;

pub use flags::*;
pub use operator::{OpCommand, OpMode, OpStatus, PointingState, Refusal};
pub use samples::*;
pub use validate::*;

/// The control period of the whole stack: one sample per service per cycle.
pub const PERIOD_NS: u64 = 1_000_000;

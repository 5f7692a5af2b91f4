//! The recorder of stillwater as a pure library: what one recorded control
//! cycle is ([`trace::TraceRow`]), how it is made from the samples of the
//! cycle ([`record::row`], the same function for the lockstep simulator and
//! the process stack), how the recorder process joins the four samples of a
//! cycle as they arrive ([`join::Joiner`]), and the CSV trace they are
//! written to and read back from ([`trace::TraceWriter`],
//! [`trace::read_trace`]). No IO but the trace file, no IPC: the recorder
//! process (`process/`) feeds it from iceoryx2.

pub mod join;
pub mod record;
pub mod recording;
pub mod rotate;
pub mod trace;

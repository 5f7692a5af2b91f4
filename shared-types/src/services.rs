//! Service names, buffer depths and overflow behaviour: the topology of the
//! data path, chosen once, here.
//!
//! Overflow: every control-path publisher is created with *safe overflow*
//! (the oldest unread sample is overwritten) and every subscriber reads the
//! newest sample and counts the gap in sequence numbers as lost. A slow
//! subscriber (the recorder) therefore can never block or stall a publisher
//! on the control path; what it misses it counts.

/// Raw hardware readings, published by `sim-hardware` (or the real drivers).
pub const HW_RAW: &str = "stillwater/hw/raw";
/// Simulated ground truth (recorder and tests only).
pub const HW_TRUTH: &str = "stillwater/hw/truth";
/// A heading source's samples (GNSS compass, magnetometer), published by
/// `sim-hardware` (or the real drivers) when the platform has one; polled
/// by `estimator`.
pub const HW_HEADING: &str = "stillwater/hw/heading";
/// Calibrated, validated sensor samples, published by `sensor`.
pub const SENSE_SAMPLE: &str = "stillwater/sense/sample";
/// Estimated state, published by `estimator`.
pub const EST_STATE: &str = "stillwater/est/state";
/// Desired torque, published by `controller`.
pub const CTRL_TORQUE: &str = "stillwater/ctrl/torque";
/// Operator commands (`stillwater cmd`), polled by `controller`.
pub const OP_COMMAND: &str = "stillwater/op/command";
/// The controller's answer to each operator command, and its 10 Hz status.
pub const OP_STATUS: &str = "stillwater/op/status";
/// The plant's state after each cycle, published by `sim-hardware` for the
/// supervisor (resume after a restart).
pub const HW_STATE: &str = "stillwater/hw/state";
/// Winch tension commands, published by `allocator`.
pub const HW_WINCH_CMD: &str = "stillwater/hw/winch-cmd";
/// Per-process statistics at 10 Hz.
pub const DIAG_STATS: &str = "stillwater/diag/stats";

/// The standby chain's services (`[redundancy] standby`): the same samples
/// as the primary chain's, each on the primary's service name with `b/`
/// after `stillwater/`. The standby reads the primary's inputs from
/// outside the chain (`hw/raw`, `hw/heading`, `op/command`).
/// `sense/sample` of `sensor-b`.
pub const B_SENSE_SAMPLE: &str = "stillwater/b/sense/sample";
/// `est/state` of `estimator-b`.
pub const B_EST_STATE: &str = "stillwater/b/est/state";
/// `ctrl/torque` of `controller-b`.
pub const B_CTRL_TORQUE: &str = "stillwater/b/ctrl/torque";
/// `op/status` of `controller-b`: its answers to the operator's commands
/// (`stillwater cmd` listens to the primary's).
pub const B_OP_STATUS: &str = "stillwater/b/op/status";
/// `hw/winch-cmd` of `allocator-b`: the drives take it in a cycle whose
/// primary command is missing, late or refused.
pub const B_HW_WINCH_CMD: &str = "stillwater/b/hw/winch-cmd";

/// History kept for late joiners: none on the control path (a stage that
/// starts acts on the next fresh sample, never on an old one).
pub const HISTORY_SIZE: usize = 0;
/// Subscriber buffer on the control path. Depth 4 absorbs one host stall of
/// a few periods; older samples are overwritten and counted as lost.
pub const CONTROL_SUBSCRIBER_BUFFER: usize = 4;
/// Subscriber buffer of the recorder: deep enough to ride out a disk stall
/// of a quarter second at 1 kHz without loss.
pub const RECORDER_SUBSCRIBER_BUFFER: usize = 256;
/// Maximum subscribers per service (the stages of both chains, recorder,
/// supervisor, monitor, tests).
pub const MAX_SUBSCRIBERS: usize = 12;
/// Maximum publishers per service (one owner, plus a replacement that starts
/// while the dead one's resources are being cleaned, plus a test injector).
pub const MAX_PUBLISHERS: usize = 3;
/// Maximum publishers of `diag/stats`: every process of the stack publishes
/// there (nine, the recorder, and replacements starting while a dead one's
/// resources are being cleaned), so it needs more than a control-path service.
pub const DIAG_STATS_MAX_PUBLISHERS: usize = 24;

/// The maximum publishers (and notifiers) of `service`: every opener of a
/// service must ask for the same limits.
pub fn max_publishers(service: &str) -> usize {
    match service {
        DIAG_STATS => DIAG_STATS_MAX_PUBLISHERS,
        OP_COMMAND => OP_COMMAND_MAX_PUBLISHERS,
        _ => MAX_PUBLISHERS,
    }
}
/// The event service a publish on `service` notifies, and that a waiting
/// subscriber of `service` listens on: the service's own, except that the
/// standby chain's commands wake the drives through `hw/winch-cmd`'s
/// event. The drives wait for both chains' commands on one listener (a
/// listener of the stack's shared-memory semaphore event has no file
/// descriptor to wait on two at once).
pub fn wake_service(service: &'static str) -> &'static str {
    match service {
        B_HW_WINCH_CMD => HW_WINCH_CMD,
        s => s,
    }
}

/// The header flags a sample on `service` must carry for its publish to
/// notify the [`wake_service`]'s listeners; `None`: every publish notifies.
/// The standby chain's commands wake the drives only while the standby
/// serves (`FLAG_STANDBY_SERVES`: the drives took its command in the cycle
/// before). While the primary leads, the drives hold a standby command
/// until the primary's comes or until the failover time, and find it then
/// by draining both chains: its wake would only interrupt the primary's
/// cycle at the drives' top priority.
pub fn wake_only_flagged(service: &str) -> Option<crate::Flags> {
    match service {
        B_HW_WINCH_CMD => Some(crate::FLAG_STANDBY_SERVES),
        _ => None,
    }
}

/// The maximum notifiers of the event service `event` (a
/// [`wake_service`]): its publishers' limit, twice that for `hw/winch-cmd`,
/// which both chains' allocators notify.
pub fn max_notifiers(event: &str) -> usize {
    match event {
        HW_WINCH_CMD => 2 * MAX_PUBLISHERS,
        s => max_publishers(s),
    }
}

/// The largest event id of every event service. The stack notifies with
/// the default id (0) only; a listener's wake drains one counter per id up
/// to this (iceoryx2's default of 255 made every drain 256 atomic swaps,
/// about 2 µs of a stage's cycle, twice per wake).
pub const EVENT_ID_MAX: usize = 0;

/// Maximum publishers of `op/command`: operators' consoles and `stillwater
/// cmd` invocations at once.
pub const OP_COMMAND_MAX_PUBLISHERS: usize = 8;
/// Commands the controller keeps queued between two of its cycles.
pub const OP_COMMAND_BUFFER: usize = 8;
/// Samples a publisher may hold loaned at once.
pub const MAX_LOANS: usize = 2;

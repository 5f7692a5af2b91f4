//! [`InputCounters`]: what an input port has received, skipped and lost.

/// What an [`Input`](super::Input) has seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct InputCounters {
    /// Samples received from the subscriber buffer.
    pub received: u64,
    /// Samples received but superseded by a newer one in the same drain: the
    /// consumer was slower than the publisher.
    pub skipped: u64,
    /// Samples never received: gaps in `header.seq` within one epoch (the
    /// buffer overflowed and the oldest were overwritten).
    pub overwritten: u64,
    /// Samples whose `seq` did not increase within the epoch.
    pub out_of_order: u64,
    /// Changes of the publisher epoch (publisher restarts).
    pub epoch_changes: u64,
    /// Drains that found nothing.
    pub empty_drains: u64,
}

impl InputCounters {
    /// Samples published that the consumer did not act on: skipped plus
    /// overwritten.
    pub fn lost(&self) -> u64 {
        self.skipped + self.overwritten
    }
}

//! The ports of the hardware process ([`HwPorts`]) and the wait until the
//! chain is connected to them ([`wait_connected`]).

use std::time::Duration;

use shared_types::services::{
    B_HW_WINCH_CMD, HW_HEADING, HW_RAW, HW_STATE, HW_TRUTH, HW_WINCH_CMD,
};
use shared_types::topology::Chain;
use shared_types::{HeadingSample, PlantSnapshot, RawHw, Truth, WinchCmd};

use super::CONNECT_TIMEOUT;
use crate::clock::{age_ns, monotonic_ns};
use crate::ipc::{Input, IpcError, IpcNode, Output};
use crate::process::{ExitError, Process, EXIT_NOT_CONNECTED};
use crate::shutdown::shutdown_requested;
use crate::stats::StatsPublisher;

/// The ports of the hardware process. The raw chain's clock has the two
/// control-path ports alone.
pub struct HwPorts {
    /// `hw/raw`.
    pub raw: Output<RawHw>,
    /// `hw/winch-cmd`.
    pub cmd: Input<WinchCmd>,
    /// `b/hw/winch-cmd`, the standby chain's commands (with the standby).
    pub cmd_b: Option<Input<WinchCmd>>,
    /// `hw/truth`, for hardware that knows its ground truth.
    pub truth: Option<Output<Truth>>,
    /// `hw/heading`, for hardware with a heading source.
    pub heading: Option<Output<HeadingSample>>,
    /// `hw/state`, the snapshot a restart resumes from.
    pub state: Option<Output<PlantSnapshot>>,
    /// `diag/stats`.
    pub stats: Option<StatsPublisher>,
}

/// How long the clock waits after the chain is connected before its first
/// tick: two silence deadlines of the stages
/// ([`crate::stage::SILENCE_PERIODS`] periods each), at which each
/// connects its ports.
pub const CONNECT_SETTLE: Duration =
    Duration::from_nanos(2 * crate::stage::SILENCE_PERIODS * shared_types::PERIOD_NS + 1_000_000);

impl HwPorts {
    /// Connects every port to the peers that appeared
    /// ([`Output::connect`], [`Input::connect`]).
    pub fn connect(&self) {
        self.raw.connect();
        self.cmd.connect();
        if let Some(b) = &self.cmd_b {
            b.connect();
        }
        if let Some(t) = &self.truth {
            t.connect();
        }
        if let Some(h) = &self.heading {
            h.connect();
        }
        if let Some(s) = &self.state {
            s.connect();
        }
    }

    /// The two control-path ports on `node`, publishing with `epoch`.
    pub fn control(node: &IpcNode, epoch: u32) -> Result<Self, IpcError> {
        let mut raw = node.output::<RawHw>(HW_RAW)?;
        raw.set_epoch(epoch);
        Ok(HwPorts {
            raw,
            cmd: node.input::<WinchCmd>(HW_WINCH_CMD)?,
            cmd_b: None,
            truth: None,
            heading: None,
            state: None,
            stats: None,
        })
    }

    /// The command port of `chain` (the standby's only with the standby).
    pub fn of(&self, chain: Chain) -> Option<&Input<WinchCmd>> {
        match chain {
            Chain::Primary => Some(&self.cmd),
            Chain::Standby => self.cmd_b.as_ref(),
        }
    }

    /// Every port of the hardware process `proc`; the standby's command
    /// port when `standby`.
    pub fn all(node: &IpcNode, proc: &Process, standby: bool) -> Result<Self, IpcError> {
        let mut p = Self::control(node, proc.epoch())?;
        if standby {
            // Polled: the standby's allocator notifies `hw/winch-cmd`'s
            // event while the standby serves (`wake_only_flagged`), so
            // `cmd`'s listener wakes the drives for both chains; else the
            // drives find its command when they drain for the primary's,
            // or at the failover time.
            p.cmd_b = Some(node.input_polled::<WinchCmd>(
                B_HW_WINCH_CMD,
                shared_types::services::CONTROL_SUBSCRIBER_BUFFER,
            )?);
        }
        let mut truth = node.output::<Truth>(HW_TRUTH)?;
        truth.set_epoch(proc.epoch());
        let mut state = node.output::<PlantSnapshot>(HW_STATE)?;
        state.set_epoch(proc.epoch());
        let mut heading = node.output::<HeadingSample>(HW_HEADING)?;
        heading.set_epoch(proc.epoch());
        p.truth = Some(truth);
        p.heading = Some(heading);
        p.state = Some(state);
        p.stats = Some(StatsPublisher::new(node, proc.spec())?);
        Ok(p)
    }

    /// Notifications that failed, on every output.
    pub fn notify_failures(&self) -> u64 {
        self.raw.notify_failures()
            + self.truth.as_ref().map_or(0, Output::notify_failures)
            + self.heading.as_ref().map_or(0, Output::notify_failures)
            + self.state.as_ref().map_or(0, Output::notify_failures)
    }
}

/// Waits until the sensor subscribes to `hw/raw` and the allocator
/// publishes on `hw/winch-cmd` (with the standby: both sensors and both
/// allocators). `Ok(false)`: shutdown was requested first.
pub fn wait_connected(ports: &HwPorts) -> Result<bool, ExitError> {
    let start = monotonic_ns();
    let chains = if ports.cmd_b.is_some() { 2 } else { 1 };
    loop {
        let subscribers = ports.raw.number_of_subscribers();
        let listeners = ports.raw.number_of_listeners();
        let publishers = ports.cmd.number_of_publishers();
        // Both chains' allocators notify `hw/winch-cmd`'s event.
        let notifiers = ports.cmd.number_of_notifiers();
        let standby_ready = ports
            .cmd_b
            .as_ref()
            .is_none_or(|b| b.number_of_publishers() > 0);
        // The standby's sensor polls `hw/raw`: one listener either way.
        if subscribers >= chains
            && listeners >= 1
            && publishers > 0
            && notifiers >= chains
            && standby_ready
        {
            ports.connect();
            // The stages connect their ports while their input is silent,
            // at every silence deadline: give them two before the first
            // tick, so that cycle 0 does not open the chain's connections
            // (a few hundred µs a stage, which made its command late).
            std::thread::sleep(CONNECT_SETTLE);
            ports.connect();
            return Ok(true);
        }
        if shutdown_requested() {
            tracing::warn!("shutdown requested before the chain connected");
            return Ok(false);
        }
        if age_ns(monotonic_ns(), start) > CONNECT_TIMEOUT.as_nanos() as u64 {
            return Err(ExitError::new(
                EXIT_NOT_CONNECTED,
                anyhow::anyhow!(
                    "the chain did not connect within {CONNECT_TIMEOUT:?}: {HW_RAW} has \
                     {subscribers} subscriber(s) (needs {chains}) and {listeners} listener(s) \
                     (needs 1), {HW_WINCH_CMD} has {publishers} publisher(s) and {notifiers} \
                     notifier(s) (needs 1 each){}",
                    if standby_ready {
                        String::new()
                    } else {
                        format!(", {B_HW_WINCH_CMD} has no publisher or no notifier yet")
                    }
                ),
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

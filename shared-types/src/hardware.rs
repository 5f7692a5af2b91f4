//! The hardware seam: what the winch drives and the IMUs do for the control
//! stack, as one trait.
//!
//! The tick loop (`runtime::tick`: the absolute-deadline clock, the wait
//! for the chain to connect, the command drain until the next tick, the
//! deadline and end-to-end accounting, the safe state at exit) is written
//! once, generic over [`Hardware`]. The simulated hardware implements it;
//! so does a driver of real winches and IMUs (`docs/hardware.md`). The
//! lockstep simulator drives the same trait on a simulated clock.
//!
//! Time: `now_ns` is the clock of every header (CLOCK_MONOTONIC in a
//! process, simulated time in the lockstep simulator); `t_ns` is time since
//! the start of the scenario, `cycle · PERIOD_NS` plus the offset into the
//! cycle. A simulation integrates its plant to `t_ns`; a real driver has
//! no use for it.

use crate::topology::Chain;
use crate::{Header, PlantSnapshot, RawHw, Reject, Truth, WinchCmd};

/// One tick of the clock: the sensors are read now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The cycle index (0 at the start of the scenario).
    pub cycle: u64,
    /// The time stamp of the readings (`origin_ns` of everything that
    /// descends from them).
    pub now_ns: u64,
}

/// The moment a winch command is checked or applied, and the chain it
/// came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arrival {
    /// Time since the start of the scenario (ns).
    pub t_ns: u64,
    /// The clock of the headers (ns).
    pub now_ns: u64,
    /// The chain whose allocator published it: each chain's commands are
    /// one stream of their own (order, epoch), checked apart.
    pub chain: Chain,
}

/// Why the drives refused a winch command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// A tension (or another field) is not a number, or out of `[0, T_max]`.
    Payload(Reject),
    /// The allocator flagged it degraded (`FLAGS_FATAL`).
    Flagged,
    /// Its header: stale, out of order, a foreign epoch, bad stamps.
    Header(Reject),
}

/// Why the hardware cannot resume from a snapshot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResumeError {
    /// A number of the snapshot is not finite.
    #[error("the snapshot holds a number that is not finite")]
    NotFinite,
    /// The hardware keeps its own state and takes none from outside.
    #[error("this hardware does not resume from a snapshot: {0}")]
    Unsupported(&'static str),
}

/// The winch drives and the IMUs, as the control stack sees them.
///
/// Every method is called from the real-time loop: none may block for
/// long, allocate after start-up, or panic on any input.
pub trait Hardware {
    /// Read every sensor at `tick`: the platform IMU, the carrier IMU, the
    /// winch encoders and tensions. The header carries `tick.cycle`,
    /// `origin_ns = stamp_ns = tick.now_ns`, the hardware's epoch and a
    /// running sequence number, and `FLAG_BRAKED` while the drives are in
    /// their safe state.
    fn read(&mut self, tick: Tick) -> RawHw;

    /// The ground truth of the last [`Self::read`] under its header, where
    /// the hardware knows it (a simulation, a motion-capture rig); `None`
    /// on a platform that only has its sensors. The tick loop asks for it
    /// once the cycle's command is in (after [`Self::apply`] and
    /// [`Self::hold_until`]): it is still the truth of the read's instant.
    fn truth(&mut self, header: Header) -> Option<Truth>;

    /// A heading sample, when the platform has a heading source and it has
    /// a new one since the last call (called once per tick, after
    /// [`Self::read`]); `None` otherwise, and always on a platform without.
    fn heading(&mut self) -> Option<crate::HeadingSample> {
        None
    }

    /// Check a winch command that arrived at `at` from `at.chain`, without
    /// applying it. The drives never trust the rest of the stack: a
    /// command that is broken, stale, out of order in its chain's stream,
    /// from a foreign publisher or flagged degraded is refused. An accepted
    /// one (and a degraded one) advances its chain's stream. The tick loop
    /// checks every command, and applies ([`Self::apply`]) the one that
    /// serves the cycle; the other chain's is compared with it.
    fn check(&mut self, cmd: &WinchCmd, at: Arrival) -> Result<(), Refusal>;

    /// Apply a command that [`Self::check`] accepted: the drives follow it
    /// (or park, for the operator's park brake) from `at` on.
    fn apply(&mut self, cmd: &WinchCmd, at: Arrival);

    /// Check and apply a command that arrived at `at` (one chain: the
    /// lockstep simulator); on a refusal the drives keep what they had.
    fn write(&mut self, cmd: &WinchCmd, at: Arrival) -> Result<(), Refusal> {
        self.check(cmd, at)?;
        self.apply(cmd, at);
        Ok(())
    }

    /// Nothing more is applied in this cycle until `t_ns`, the next tick
    /// (the drives hold the last command). A simulation integrates its
    /// plant ahead in the slack of the cycle and may take the readings of
    /// `t_ns` there, for [`Self::read`] to stamp; a driver may do nothing.
    fn hold_until(&mut self, t_ns: u64);

    /// Enter the safe state now (brakes on, cable lengths held), e.g. when
    /// the process is told to stop. Returns whether the drives are in it.
    fn enter_safe_state(&mut self) -> bool;

    /// The state after `cycle`, published for a restart of this process.
    fn snapshot(&self, cycle: u64, now_ns: u64) -> PlantSnapshot;

    /// Take up the state of a snapshot of an earlier instance of this
    /// process (the real platform does not reset when its driver restarts).
    fn resume(&mut self, snapshot: &PlantSnapshot) -> Result<(), ResumeError>;
}

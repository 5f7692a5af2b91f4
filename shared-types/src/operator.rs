//! The operator's channel: one command sample (`op/command`) and one answer
//! per command (`op/status`), both fixed-size and `#[repr(C)]` like every
//! sample of the stack. The controller reads the commands (polled once per
//! cycle, no listener) and answers each one; it also publishes its status
//! at 10 Hz, unprompted (`command_seq == 0`), for monitors.
//!
//! Angles are radians on the wire; the frame of a target is the mode's:
//! {S} for world-hold, {O} for carrier-hold and park.

#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use crate::samples::{HasHeader, Header};

/// What an operator can ask for (`OpCommand::mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum OpMode {
    /// Hold the camera fixed in the world frame {S} at `target` (Z-Y-X Euler).
    WorldHold = 1,
    /// Hold the camera fixed relative to the catamaran {O} at `target`.
    CarrierHold = 2,
    /// Follow the paper's Eq. 53 sine, for demonstration.
    TrackSine = 3,
    /// Slew to the stow attitude, then brake the winches.
    Park = 4,
    /// Release the brake and go back to the mode before the park.
    Unpark = 5,
    /// Change nothing; answer with the mode and target in force.
    Status = 6,
    /// world-hold holds the heading it has now in the world (`lock`).
    HeadingLock = 7,
    /// world-hold's pan follows the catamaran's heading through a low-pass
    /// of time constant `target[0]` (s; 0: the launch file's).
    HeadingFollow = 8,
}

impl OpMode {
    /// Every mode, in code order.
    pub const ALL: [OpMode; 8] = [
        OpMode::WorldHold,
        OpMode::CarrierHold,
        OpMode::TrackSine,
        OpMode::Park,
        OpMode::Unpark,
        OpMode::Status,
        OpMode::HeadingLock,
        OpMode::HeadingFollow,
    ];

    /// The mode with wire code `code`.
    pub fn from_code(code: u32) -> Option<OpMode> {
        OpMode::ALL.into_iter().find(|m| *m as u32 == code)
    }

    /// The command-line spelling.
    pub fn name(self) -> &'static str {
        match self {
            OpMode::WorldHold => "world-hold",
            OpMode::CarrierHold => "carrier-hold",
            OpMode::TrackSine => "track-sine",
            OpMode::Park => "park",
            OpMode::Unpark => "unpark",
            OpMode::Status => "status",
            OpMode::HeadingLock => "heading-lock",
            OpMode::HeadingFollow => "heading-follow",
        }
    }

    /// The mode spelled `name`.
    pub fn from_name(name: &str) -> Option<OpMode> {
        OpMode::ALL.into_iter().find(|m| m.name() == name)
    }
}

/// What the platform is doing (`OpStatus::state`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PointingState {
    /// Following the launch file's `[reference]` scenario (no operator
    /// command accepted yet in a fixed-scenario run).
    Scenario = 0,
    /// Holding (or slewing to) a target in {S}.
    WorldHold = 1,
    /// Holding (or slewing to) a target in {O}.
    CarrierHold = 2,
    /// Following Eq. 53.
    TrackSine = 3,
    /// Slewing to the stow attitude; the brake follows.
    Parking = 4,
    /// At the stow attitude, winches braked.
    Parked = 5,
    /// Brake released, holding the stow attitude while the drives take over.
    Unparking = 6,
}

impl PointingState {
    /// Every state, in code order.
    pub const ALL: [PointingState; 7] = [
        PointingState::Scenario,
        PointingState::WorldHold,
        PointingState::CarrierHold,
        PointingState::TrackSine,
        PointingState::Parking,
        PointingState::Parked,
        PointingState::Unparking,
    ];

    /// The state with wire code `code`.
    pub fn from_code(code: u32) -> Option<PointingState> {
        PointingState::ALL.into_iter().find(|m| *m as u32 == code)
    }

    /// Its name in reports and monitors.
    pub fn name(self) -> &'static str {
        match self {
            PointingState::Scenario => "scenario",
            PointingState::WorldHold => "world-hold",
            PointingState::CarrierHold => "carrier-hold",
            PointingState::TrackSine => "track-sine",
            PointingState::Parking => "parking",
            PointingState::Parked => "parked",
            PointingState::Unparking => "unparking",
        }
    }
}

/// Why a command was refused (`OpStatus::reason`); 0: accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Refusal {
    /// A number of the command is NaN or infinite.
    NonFinite = 1,
    /// A number is outside what the command allows (angles beyond the
    /// Euler domain or the launch file's workspace, a negative slew).
    OutOfRange = 2,
    /// The mode code is none of [`OpMode`].
    UnknownMode = 3,
    /// The command's stamp is too old, or in the future.
    Stale = 4,
    /// The sequence number is not newer than the issuer's last one.
    Replayed = 5,
    /// No feasible cable tensions at that attitude (with the platform's
    /// weight and the expected wave torque), or beyond the cable geometry.
    Unreachable = 6,
    /// The winches are braked (parked): unpark first.
    Parked = 7,
    /// `unpark` while not parked.
    NotParked = 8,
    /// Too many target changes still blending; retry when one has ended.
    Busy = 9,
}

impl Refusal {
    /// Every reason, in code order.
    pub const ALL: [Refusal; 9] = [
        Refusal::NonFinite,
        Refusal::OutOfRange,
        Refusal::UnknownMode,
        Refusal::Stale,
        Refusal::Replayed,
        Refusal::Unreachable,
        Refusal::Parked,
        Refusal::NotParked,
        Refusal::Busy,
    ];

    /// The reason with wire code `code`.
    pub fn from_code(code: u32) -> Option<Refusal> {
        Refusal::ALL.into_iter().find(|m| *m as u32 == code)
    }

    /// Its name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Refusal::NonFinite => "non-finite",
            Refusal::OutOfRange => "out-of-range",
            Refusal::UnknownMode => "unknown-mode",
            Refusal::Stale => "stale",
            Refusal::Replayed => "replayed",
            Refusal::Unreachable => "unreachable",
            Refusal::Parked => "parked",
            Refusal::NotParked => "not-parked",
            Refusal::Busy => "busy",
        }
    }
}

/// `op/command`: one operator command.
///
/// `header.seq` must increase from one command of an issuer to the next
/// (`stillwater cmd` uses its CLOCK_MONOTONIC reading); `header.stamp_ns`
/// (= `origin_ns`) is when it was issued, on CLOCK_MONOTONIC; `cycle`,
/// `epoch` and `flags` are not used.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct OpCommand {
    pub header: Header,
    /// The issuing process (its pid), echoed in the answer.
    pub issuer_pid: u32,
    /// `OpMode as u32`.
    pub mode: u32,
    /// The target attitude, Z-Y-X Euler [α, β, γ] (rad), in the mode's
    /// frame; unused by track-sine, park, unpark, status and heading-lock;
    /// heading-follow: [time constant (s), 0, 0].
    pub target: [f64; 3],
    /// Slew-rate limit of this move (rad/s); 0: the launch file's
    /// `operator.slew_max_deg_s`, which a command may lower, not raise.
    pub slew_rad_s: f64,
}

/// `op/status`: the controller's answer to one command (`command_seq` its
/// `header.seq`), or, with `command_seq == 0`, its unprompted 10 Hz status.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct OpStatus {
    pub header: Header,
    /// The `header.seq` of the command answered; 0: no command.
    pub command_seq: u64,
    /// The issuer of the command answered (0: none).
    pub issuer_pid: u32,
    /// The mode code of the command answered, as it came (0: none).
    pub command_mode: u32,
    /// The target of the command answered (rad), as it came.
    pub command_target: [f64; 3],
    /// The slew of the command answered (rad/s), as it came.
    pub command_slew_rad_s: f64,
    /// 1 accepted, 0 refused (or no command).
    pub accepted: u32,
    /// `Refusal as u32` when refused, else 0.
    pub reason: u32,
    /// `PointingState as u32` now in force (after the command).
    pub state: u32,
    /// 1 while a target change is still blending in.
    pub moving: u32,
    /// The target now in force (rad), in the frame of `state`.
    pub target: [f64; 3],
    /// The slew-rate limit now in force (rad/s).
    pub slew_rad_s: f64,
    /// The follow time constant in force (s).
    pub follow_tau_s: f64,
    /// The time origin t₀ of track-sine's Eq. 53 in force (scenario s):
    /// the reference is the sine of t − t₀ (0 for the launch scenario's).
    pub sine_t0_s: f64,
    /// The reference of the last control cycle, relative to {O} (rad).
    pub reference: [f64; 3],
    /// Commands accepted and refused since the controller started.
    pub accepted_total: u64,
    pub refused_total: u64,
    /// The heading world-hold holds: 0 lock, 1 follow.
    pub heading: u32,
    pub _pad: u32,
    /// The yaw of world-hold's frame {F} in {S} (rad): 0 in a lock that
    /// never followed; a restarted controller takes the frame up here.
    pub frame_yaw_rad: f64,
}

impl HasHeader for OpCommand {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

impl HasHeader for OpStatus {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_names_round_trip() {
        for m in OpMode::ALL {
            assert_eq!(OpMode::from_code(m as u32), Some(m));
            assert_eq!(OpMode::from_name(m.name()), Some(m));
        }
        assert_eq!(OpMode::from_code(0), None);
        assert_eq!(OpMode::from_code(9), None);
        for s in PointingState::ALL {
            assert_eq!(PointingState::from_code(s as u32), Some(s));
        }
        for r in Refusal::ALL {
            assert_eq!(Refusal::from_code(r as u32), Some(r));
        }
        assert_eq!(Refusal::from_code(0), None);
    }

    #[test]
    fn samples_are_fixed_size() {
        assert_eq!(core::mem::size_of::<OpCommand>(), 40 + 8 + 4 * 8);
        assert_eq!(
            core::mem::size_of::<OpStatus>(),
            // header, command (seq, pid + mode, target, slew), four u32,
            // target, slew, follow τ, sine t₀, reference, totals, heading + pad,
            // frame yaw
            40 + 8 + 8 + 3 * 8 + 8 + 16 + 3 * 8 + 8 + 8 + 8 + 3 * 8 + 16 + 8 + 8
        );
    }
}

//! Health flags carried in [`crate::Header::flags`] and in per-reading masks.
//!
//! A flag set by a stage travels downstream: a stage ORs the flags of its
//! inputs into its output, so the winch side sees the health of the whole
//! chain that produced its command.

/// Bit set of health flags.
pub type Flags = u32;

/// A sensor reading was not finite.
pub const FLAG_NON_FINITE: Flags = 1 << 0;
/// A sensor reading was outside its physical range.
pub const FLAG_OUT_OF_RANGE: Flags = 1 << 1;
/// A noisy sensor repeated exactly the same value for too long.
pub const FLAG_STUCK: Flags = 1 << 2;
/// Forward kinematics did not converge (or its residual was too large).
pub const FLAG_FK_POOR: Flags = 1 << 3;
/// The estimator ran on prediction only this cycle (no usable measurement).
pub const FLAG_EST_PREDICT_ONLY: Flags = 1 << 4;
/// The estimator is not yet initialised (first cycles after a (re)start).
pub const FLAG_EST_INIT: Flags = 1 << 5;
/// The tension distribution was infeasible: the tensions were saturated.
pub const FLAG_TENSION_SATURATED: Flags = 1 << 6;
/// The controller's output was limited.
pub const FLAG_TORQUE_LIMITED: Flags = 1 << 7;
/// A stage received no valid input and degraded (held or zeroed its output).
pub const FLAG_DEGRADED: Flags = 1 << 8;
/// The winch drives are braked (holding cable lengths).
pub const FLAG_BRAKED: Flags = 1 << 9;
/// The input was stale (older than allowed) when it was used.
pub const FLAG_STALE_INPUT: Flags = 1 << 10;
/// The stage restarted recently and runs its bumpless start.
pub const FLAG_RESTARTED: Flags = 1 << 11;
/// The last cycle of the scenario: the clock stops after it, so the silence
/// that follows is the end of the run, not a fault.
pub const FLAG_LAST_CYCLE: Flags = 1 << 12;
/// The operator parked the platform: the controller sets it on its torque
/// command once the stow attitude is reached, and the winch drives brake
/// (hold the cable lengths) for as long as their commands carry it.
pub const FLAG_PARK_BRAKE: Flags = 1 << 13;
/// The reference left the attitudes the cables can hold (e.g. a world-hold
/// whose heading drifted far from the catamaran's) and was held at the
/// edge of the workspace.
pub const FLAG_REFERENCE_LIMITED: Flags = 1 << 14;
/// The estimator leaves a sensor out (the sensor stage found its channel
/// invalid, or the estimator's own checks found it faulty: a jump, a
/// knock, a stopped heading source); `EstState::sensor_faults` says which.
pub const FLAG_SENSOR_FAULT: Flags = 1 << 15;
/// A sensor delivered no new reading for `sensor.silent_cycles` cycles in
/// a row (it stopped).
pub const FLAG_SILENT: Flags = 1 << 16;
/// The winch drives took the standby chain's command in the cycle before
/// (the hardware sets it on `hw/raw`; every stage passes it on). A
/// controller whose chain did not serve holds its sliding surfaces at zero
/// (it tracks, as a bumpless start does), so its integrals never wind up
/// against an error its commands do not act on.
pub const FLAG_STANDBY_SERVES: Flags = 1 << 17;

/// Flags that make a sample unusable for control: a command carrying any of
/// these must never reach the winches. A stage that cannot produce a sound
/// output says so with `FLAG_DEGRADED`; the channel-level flags (non-finite,
/// out of range, stuck) are informative only, because the stage that sets
/// them has already replaced the bad value and cleared its `valid` bit.
pub const FLAGS_FATAL: Flags = FLAG_DEGRADED;

/// Human names of the flag bits, for logs and reports.
pub const FLAG_NAMES: [(Flags, &str); 18] = [
    (FLAG_NON_FINITE, "non-finite"),
    (FLAG_OUT_OF_RANGE, "out-of-range"),
    (FLAG_STUCK, "stuck"),
    (FLAG_FK_POOR, "fk-poor"),
    (FLAG_EST_PREDICT_ONLY, "est-predict-only"),
    (FLAG_EST_INIT, "est-init"),
    (FLAG_TENSION_SATURATED, "tension-saturated"),
    (FLAG_TORQUE_LIMITED, "torque-limited"),
    (FLAG_DEGRADED, "degraded"),
    (FLAG_BRAKED, "braked"),
    (FLAG_STALE_INPUT, "stale-input"),
    (FLAG_RESTARTED, "restarted"),
    (FLAG_LAST_CYCLE, "last-cycle"),
    (FLAG_PARK_BRAKE, "park-brake"),
    (FLAG_REFERENCE_LIMITED, "reference-limited"),
    (FLAG_SENSOR_FAULT, "sensor-fault"),
    (FLAG_SILENT, "silent"),
    (FLAG_STANDBY_SERVES, "standby-serves"),
];

/// Per-channel validity bits of a [`crate::SenseSample`] (`valid` field).
pub const CH_GYRO_P: u32 = 1 << 0;
/// Platform accelerometer.
pub const CH_ACCEL_P: u32 = 1 << 1;
/// Carrier gyro.
pub const CH_GYRO_O: u32 = 1 << 2;
/// Carrier accelerometer.
pub const CH_ACCEL_O: u32 = 1 << 3;
/// Winch encoder `i` is bit `4 + i`.
pub const CH_ENCODER_0: u32 = 1 << 4;
/// All channels valid.
pub const CH_ALL: u32 = 0xFF;
/// The heading source (`hw/heading`): not a channel of `SenseSample`, but a
/// bit of `EstState::sensor_faults` when the estimator rejects it.
pub const CH_HEADING: u32 = 1 << 8;
/// A bit of `EstState::sensor_faults`: the platform gyro and the carrier
/// gyro disagree about the carrier's rate by more than the encoders allow
/// (one of them jumped; which one the rates alone cannot tell).
pub const FAULT_GYROS_DISAGREE: u32 = 1 << 9;
/// A bit of `EstState::sensor_faults`: the two accelerometers disagree
/// (their difference stepped away from its learnt value: one of them
/// jumped, and the estimator has not yet found which).
pub const FAULT_ACCELS_DISAGREE: u32 = 1 << 10;
/// Names of the bits of `EstState::sensor_faults`, by bit index.
pub const SENSOR_FAULT_NAMES: [&str; 11] = [
    "gyro_p",
    "accel_p",
    "gyro_o",
    "accel_o",
    "encoder_0",
    "encoder_1",
    "encoder_2",
    "encoder_3",
    "heading",
    "gyros-disagree",
    "accels-disagree",
];

/// Names of the set bits of `flags`, joined with `,` (for logs; allocates).
pub fn flag_names(flags: Flags) -> String {
    let names: Vec<&str> = FLAG_NAMES
        .iter()
        .filter(|(bit, _)| flags & bit != 0)
        .map(|(_, n)| *n)
        .collect();
    names.join(",")
}

//! One fixed-size sample type per service. All are `#[repr(C)]`, `Copy`,
//! contain no pointers and derive `ZeroCopySend`, so they can live in
//! iceoryx2 shared memory as they are.

#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use crate::flags::Flags;

/// The common header of every sample.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    bytemuck::Pod,
    bytemuck::Zeroable,
)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct Header {
    /// The publisher's own sequence number: +1 per published sample, restarts
    /// at 0 with a new `epoch`.
    pub seq: u64,
    /// The hardware cycle this sample descends from (the sim-hardware tick
    /// index; scenario time is `cycle * PERIOD_NS`).
    pub cycle: u64,
    /// When the raw sensor reading this sample descends from was taken
    /// (CLOCK_MONOTONIC ns; simulated ns in the lockstep simulator).
    pub origin_ns: u64,
    /// When this sample was published (same clock as `origin_ns`).
    pub stamp_ns: u64,
    /// The publisher's epoch: a new value after every (re)start.
    pub epoch: u32,
    /// Health flags (see [`crate::flags`]), ORed along the chain.
    pub flags: Flags,
}

impl Header {
    /// A header for the output derived from `input`, with this stage's own
    /// sequence, epoch and stamp. The origin, the cycle and the flags travel.
    pub fn derived(input: &Header, seq: u64, epoch: u32, stamp_ns: u64, own_flags: Flags) -> Self {
        Header {
            seq,
            cycle: input.cycle,
            origin_ns: input.origin_ns,
            stamp_ns,
            epoch,
            flags: input.flags | own_flags,
        }
    }
}

/// `hw/raw`: what the hardware reports every cycle, in sensor units before
/// calibration (SI, but with each sensor's scale error and offset).
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct RawHw {
    pub header: Header,
    /// Platform IMU gyro: absolute angular rate of {P}, in {P} (rad/s).
    pub gyro_p: [f64; 3],
    /// Platform IMU accelerometer: specific force at the joint centre, in {P} (m/s²).
    pub accel_p: [f64; 3],
    /// Carrier IMU gyro: angular rate of {O} relative to {S}, in {O} (rad/s).
    pub gyro_o: [f64; 3],
    /// Carrier IMU accelerometer: specific force at O, in {O} (m/s²).
    pub accel_o: [f64; 3],
    /// Winch encoders: the four cable lengths (m).
    pub cable_len: [f64; 4],
    /// Winch load cells: the tension each drive applies (N).
    pub tension_meas: [f64; 4],
    /// The channels (`CH_*` bits) whose sensor delivered no new reading
    /// for this cycle (its data counter did not advance): their values are
    /// the last ones it delivered. 0: every reading is new.
    pub stale: u32,
    pub _pad: u32,
}

/// `hw/truth`: the simulated plant's true state, for the recorder and the
/// tests only. No control stage subscribes to it.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct Truth {
    pub header: Header,
    /// Attitude of {P} relative to {O}, Z-Y-X Euler angles [α, β, γ] (rad).
    pub theta: [f64; 3],
    /// Body rate of {P} relative to {O}, in {P} (rad/s).
    pub omega_p: [f64; 3],
    /// Attitude of the camera ({P}) in {S}, Z-Y-X Euler angles (rad).
    pub theta_cam_s: [f64; 3],
    /// Attitude of the catamaran {O} in {S}, Z-Y-X Euler angles (rad).
    pub theta_o: [f64; 3],
    /// Angular rate of {O} in {S}, in {O} (rad/s).
    pub omega_o: [f64; 3],
    /// Wave torque on the end-effector, in {P} (N·m).
    pub wave_torque_p: [f64; 3],
    /// Tensions the drives apply (N).
    pub tension: [f64; 4],
    /// The sensors' present biases (the simulated errors, for judging the
    /// estimator): platform gyro in {P} (rad/s), platform accelerometer in
    /// {P} (m/s²), carrier gyro in {O} (rad/s), carrier accelerometer in
    /// {O} (m/s²).
    pub gyro_bias_p: [f64; 3],
    pub accel_bias_p: [f64; 3],
    pub gyro_bias_o: [f64; 3],
    pub accel_bias_o: [f64; 3],
    /// Their difference as the estimator sees it, `b_ap − Rᵀ b_ao` in {P}.
    pub accel_bias_diff_p: [f64; 3],
    /// Non-zero while the drives are braked.
    pub braked: u32,
    pub _pad: u32,
}

/// `hw/heading`: a heading source on the catamaran (a GNSS compass, a
/// magnetometer), at its own rate.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct HeadingSample {
    pub header: Header,
    /// Yaw of {O} in {S}, Z-Y-X (rad, in (−π, π]).
    pub heading_rad: f64,
    /// Its 1-σ uncertainty as the source states it (rad).
    pub sigma_rad: f64,
}

/// `sense/sample`: calibrated, validated sensor readings in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct SenseSample {
    pub header: Header,
    /// Absolute angular rate of {P}, in {P} (rad/s).
    pub gyro_p: [f64; 3],
    /// Specific force at the joint centre, in {P} (m/s²).
    pub accel_p: [f64; 3],
    /// Angular rate of {O} in {S}, in {O} (rad/s).
    pub gyro_o: [f64; 3],
    /// Specific force at O, in {O} (m/s²).
    pub accel_o: [f64; 3],
    /// Cable lengths (m).
    pub cable_len: [f64; 4],
    /// Per-channel validity (`CH_*` bits): a cleared bit means "do not use".
    pub valid: u32,
    pub _pad: u32,
}

/// `est/state`: the estimated state the controller acts on.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct EstState {
    pub header: Header,
    /// Attitude of {P} relative to {O}, Z-Y-X Euler angles (rad).
    pub theta: [f64; 3],
    /// Body rate of {P} relative to {O}, in {P} (rad/s).
    pub omega_p: [f64; 3],
    /// Estimated platform gyro bias, in {P} (rad/s).
    pub gyro_bias_p: [f64; 3],
    /// Estimated carrier gyro bias, in {O} (rad/s).
    pub gyro_bias_o: [f64; 3],
    /// Estimated difference of the accelerometers' biases, `b_ap − Rᵀ b_ao`
    /// in {P} (m/s²): the part of them that is observable (their common
    /// part looks like a tilt; the launch file's calibration removes it).
    pub accel_bias_diff_p: [f64; 3],
    /// Variance of the carrier attitude `theta_o` per axis (rad²): yaw's
    /// grows without bound without a heading source.
    pub theta_o_var: [f64; 3],
    /// Variance of the attitude estimate per axis (rad²).
    pub theta_var: [f64; 3],
    /// Attitude of {O} in {S}, Z-Y-X Euler angles (rad).
    pub theta_o: [f64; 3],
    /// Angular rate of {O} in {S}, in {O} (rad/s).
    pub omega_o: [f64; 3],
    /// Angular acceleration of {O} in {S}, in {O} (rad/s²).
    pub alpha_o: [f64; 3],
    /// Specific force at O, in {O} (m/s²): acceleration of O minus gravity.
    pub specific_force_o: [f64; 3],
    /// RMS residual of the forward kinematics of this cycle (m).
    pub fk_residual_m: f64,
    /// Gauss-Newton iterations forward kinematics used this cycle.
    pub fk_iterations: u32,
    /// The sensors left out this cycle (`CH_*` bits, `CH_HEADING`): the
    /// channels the sensor stage marked invalid (stopped, stuck, out of
    /// range) and those the estimator finds faulty itself (an encoder or an
    /// accelerometer that jumped, a heading source that stopped, stuck or
    /// jumped), and `FAULT_GYROS_DISAGREE` while the two gyros disagree
    /// with the encoders (one of them jumped).
    pub sensor_faults: u32,
    /// How many times a sensor was found faulty since the start (each
    /// onset of a bit of `sensor_faults`).
    pub sensor_fault_count: u32,
    /// Non-zero while the yaw of `theta_o` is held to a heading source
    /// (a fresh heading sample fused within `estimator.heading_timeout_s`);
    /// 0: yaw from the gyros alone.
    pub heading_aided: u32,
}

/// `ctrl/torque`: the torque the controller wants on the end-effector.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct TorqueCmd {
    pub header: Header,
    /// Desired cable torque about P, in {P} (N·m).
    pub torque_p: [f64; 3],
    /// The attitude estimate the torque was computed at (rad): the allocator
    /// builds its Jacobian there.
    pub theta: [f64; 3],
    /// The reference attitude of this cycle (rad).
    pub theta_d: [f64; 3],
    /// The rate command of this cycle, in {P} (rad/s).
    pub omega_d: [f64; 3],
    /// The law's sliding variables after this cycle: DIGFTSMC's attitude
    /// surface s₁ (Eq. 31, in the law's unit, degrees), GFTSMC's or SMC's
    /// single surface (Eqs. 55, 58, rad/s). The other chain's controller
    /// starts from them when it takes over (`docs/redundancy.md`).
    pub s1: [f64; 3],
    /// DIGFTSMC's rate surface s₂ (Eq. 39, rad/s); zero for the single-loop laws.
    pub s2: [f64; 3],
    /// Which controller produced it (`ControllerId as u32`).
    pub controller: u32,
    pub _pad: u32,
}

/// `hw/winch-cmd`: the four tension set-points for the winch drives.
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct WinchCmd {
    pub header: Header,
    /// Tension set-points (N).
    pub tension: [f64; 4],
    /// The torque these tensions produce, in {P} (N·m), at the allocator's attitude.
    pub torque_p: [f64; 3],
    /// The tension distribution's null-space coefficient λ (N).
    pub lambda: f64,
}

/// `hw/state`: the plant's state after each cycle, published by
/// sim-hardware for the supervisor, which keeps the latest so that a
/// restarted sim-hardware resumes the plant where it was (the fields of
/// `sim_hardware::PlantState`; `header.cycle` is the cycle it closes). A
/// restarted hardware process resumes from it (`--resume FILE`, this sample
/// as JSON).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    bytemuck::Pod,
    bytemuck::Zeroable,
)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct PlantSnapshot {
    pub header: Header,
    /// Plant time (ns since the start of the scenario).
    pub t_ns: u64,
    /// Attitude [α, β, γ] of {P} in {O} (rad).
    pub theta: [f64; 3],
    /// Body rate in {P} (rad/s).
    pub omega_p: [f64; 3],
    /// The drives' tension set-points (N).
    pub setpoint: [f64; 4],
    /// The tensions the drives apply when driving (N).
    pub applied: [f64; 4],
    /// The brake's held cable lengths (m).
    pub hold_len: [f64; 4],
    /// The brake's tensions at engagement (N).
    pub hold_tension: [f64; 4],
    /// 1: the drives are braked.
    pub braked: u32,
    pub _pad: u32,
}

impl PlantSnapshot {
    /// True if every number is finite (a snapshot to resume from).
    pub fn is_finite(&self) -> bool {
        self.theta
            .iter()
            .chain(&self.omega_p)
            .chain(&self.setpoint)
            .chain(&self.applied)
            .chain(&self.hold_len)
            .chain(&self.hold_tension)
            .all(|x| x.is_finite())
    }
}

/// Controller identifiers on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControllerId {
    Digftsmc = 1,
    Gftsmc = 2,
    Smc = 3,
}

/// Every sample type has a header.
pub trait HasHeader {
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! impl_has_header {
    ($($t:ty),*) => {$(
        impl HasHeader for $t {
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        }
    )*};
}
impl_has_header!(
    RawHw,
    HeadingSample,
    Truth,
    SenseSample,
    EstState,
    TorqueCmd,
    WinchCmd,
    PlantSnapshot
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_fixed_size_and_aligned() {
        // The sizes are part of the wire contract: a change here is a
        // protocol change and must be deliberate.
        assert_eq!(core::mem::size_of::<Header>(), 40);
        assert_eq!(core::mem::size_of::<RawHw>(), 40 + 20 * 8 + 8);
        assert_eq!(core::mem::size_of::<SenseSample>(), 40 + 16 * 8 + 8);
        assert_eq!(core::mem::size_of::<WinchCmd>(), 40 + 8 * 8);
        assert_eq!(core::mem::align_of::<EstState>(), 8);
    }
}

/// `diag/stats`: per-process statistics, published at 10 Hz by every
/// process (see `runtime::stats`). Counters and latencies are cumulative
/// since start, except the `*_1s_ns` figures: those of the last completed
/// interval of about one second (0 until one has completed, or when it
/// held no value).
#[derive(Debug, Clone, Copy, PartialEq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[repr(C)]
pub struct Stats {
    pub header: Header,
    /// Which process: 1 sim-hardware, 2 sensor, 3 estimator, 4 controller, 5 allocator.
    pub process: u32,
    /// The operating-system process id.
    pub pid: u32,
    /// Cycles computed since start.
    pub cycles: u64,
    /// Input samples rejected by validation since start.
    pub rejected: u64,
    /// Input samples lost (overwritten or skipped) since start.
    pub lost: u64,
    /// Deadline misses since start.
    pub deadline_misses: u64,
    /// 99th percentile of the input age on receipt (ns).
    pub input_age_p99_ns: u64,
    /// 99th percentile of the compute time (ns).
    pub compute_p99_ns: u64,
    /// Largest compute time (ns).
    pub compute_max_ns: u64,
    /// +1 per published stats sample: a frozen value means a hung process.
    pub heartbeat: u64,
    /// Median compute time over the last completed ~1 s interval (ns).
    pub compute_p50_1s_ns: u64,
    /// 99th percentile of the compute time over that interval (ns).
    pub compute_p99_1s_ns: u64,
    /// 99th percentile of the input age on receipt over that interval (ns).
    pub input_age_p99_1s_ns: u64,
}

impl_has_header!(Stats);

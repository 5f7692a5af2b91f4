//! The simulated hardware of stillwater, as a pure stage library: the rigid
//! end-effector on its spherical joint, four cables and winch drives, random
//! P-M waves, the catamaran's motion, the platform IMU, the carrier IMU and
//! the winch encoders.
//!
//! [`SimHardware`] is the clock and the physics. It implements the hardware
//! seam, [`shared_types::hardware::Hardware`] ([`seam`]), through which its
//! process's tick loop and the lockstep simulator drive it; underneath are
//! three calls:
//! - [`SimHardware::sample`] at each tick: the raw readings of this instant;
//! - [`SimHardware::apply`] when a winch command arrives: the drives take it
//!   at once (zero-order hold);
//! - [`SimHardware::advance_to`] in between: RK4 sub-steps of the plant;
//!   the seam's `hold_until` then takes the next tick's readings
//!   ([`SimHardware::read_ahead`]), which the tick stamps.

pub mod config;
pub mod faults;
pub mod plant;
pub mod seam;
pub mod sensors;
pub mod state;
pub mod winch;

pub use config::{HardwareConfig, InitialState, SimConfig, WinchConfig};
pub use plant::{Plant, PlantState};
pub use shared_types::hardware::Refusal;
pub use winch::WinchDrives;

use platform::catamaran::CatamaranParams;
use platform::params::{ParamError, PlatformParams};
use platform::sensors::SensorSpecs;
use platform::waves::WaveParams;
use shared_types::topology::Chain;
use shared_types::*;

/// Everything the hardware stage is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct HardwareSetup {
    pub platform: PlatformParams,
    pub waves: WaveParams,
    pub catamaran: CatamaranParams,
    pub sensors: SensorSpecs,
    pub hardware: HardwareConfig,
    /// Seed of the waves and the sensor errors.
    pub seed: u64,
}

impl HardwareSetup {
    /// Refuse a set-up that makes no sense, naming the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.platform.validate()?;
        self.waves.validate()?;
        self.catamaran.validate()?;
        self.sensors.validate()?;
        self.hardware.validate()
    }
}

/// Counters of the hardware stage.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HardwareCounters {
    /// Winch commands applied.
    pub commands_applied: u64,
    /// Winch commands refused (invalid, non-finite, degraded, out of order).
    pub commands_rejected: u64,
    /// Raw samples published.
    pub samples: u64,
}

/// The simulated hardware stage.
pub struct SimHardware {
    plant: Plant,
    winches: WinchDrives,
    imus: sensors::SensorModel,
    period_ns: u64,
    epoch: u32,
    seq: u64,
    /// Each chain's command stream.
    last_cmd: [SeqTracker; 2],
    ranges: Ranges,
    counters: HardwareCounters,
    /// The header of the last read (a heading sample carries it).
    last_header: Header,
    /// Sensors that stop, stick or jump.
    faults: faults::SensorFaults,
    /// The truth of the instant of the last [`Hardware::read`], taken just
    /// before the plant moved or took a command after it; `None` while it
    /// has not (no read yet, or nothing changed since: the truth is the
    /// plant's present one). The tick loop asks for the truth after the
    /// cycle's command is in, so that computing it (the waves' hundred
    /// components, the carrier's motion, the cables' tensions: a few µs)
    /// is not on the chain's path between the sample and the sensor.
    ///
    /// [`Hardware::read`]: shared_types::hardware::Hardware::read
    truth_at_read: Option<Truth>,
    /// The readings of the next tick's instant, taken when the plant got
    /// there in the slack of the cycle before ([`Self::read_ahead`]); `None`
    /// once anything the readings depend on changed since.
    ahead: Option<Ahead>,
}

/// Readings taken ahead of their tick: the plant's state at `t_ns` does not
/// change between the end of one cycle and the next tick, so the IMUs' and
/// encoders' models (noise, biases, the carrier's motion, the cables'
/// lengths) run in the slack and the tick only stamps them, as a real
/// driver reads the registers its sensors filled.
#[derive(Debug, Clone)]
struct Ahead {
    t_ns: u64,
    raw: RawHw,
    /// The sensor models before the readings: a dropped read is undone, so
    /// that the noise and the biases go on as if it had not been taken.
    before: sensors::ReadState,
}

impl SimHardware {
    /// A plant at its initial state at t = 0, with the drives at pre-tension.
    pub fn new(setup: &HardwareSetup, epoch: u32) -> Result<Self, ParamError> {
        setup.validate()?;
        let plant = Plant::new(setup);
        let winches = WinchDrives::new(&setup.platform, &setup.hardware.winch);
        let imus = sensors::SensorModel::new(&setup.sensors.effective(), setup.seed);
        let faults = faults::SensorFaults::new(&setup.hardware.sim.sensor_faults()?);
        let ranges = Ranges {
            tension_max: setup.platform.tension_max_n,
            ..Ranges::default()
        };
        Ok(SimHardware {
            plant,
            winches,
            imus,
            period_ns: PERIOD_NS,
            epoch,
            seq: 0,
            last_cmd: [SeqTracker::default(); 2],
            ranges,
            counters: HardwareCounters::default(),
            last_header: Header::default(),
            faults,
            truth_at_read: None,
            ahead: None,
        })
    }

    /// Simulated time of the plant (ns since the start of the scenario).
    pub fn time_ns(&self) -> u64 {
        self.plant.time_ns()
    }

    /// The cycle index of the present instant.
    pub fn cycle(&self) -> u64 {
        self.plant.time_ns() / self.period_ns
    }

    /// Integrate the plant up to `t_ns` (simulated time), holding the drives'
    /// set-points. A time in the past is ignored.
    pub fn advance_to(&mut self, t_ns: u64) {
        self.plant.advance_to(t_ns, &mut self.winches);
    }

    /// Take the readings of the present instant now, for the read at it
    /// ([`Self::sample_raw`] stamps them): the hardware seam's
    /// `hold_until` does this once the plant reached the next tick, so
    /// that the sensor models run in the slack and not between the tick
    /// and the sample. Anything that changes the drives or the plant
    /// before the read drops them, and the read then takes its own.
    pub fn read_ahead(&mut self) {
        self.drop_ahead();
        let t_ns = self.plant.time_ns();
        let before = self.imus.read_state();
        let dt = self.period_ns as f64 * 1e-9;
        let raw = self
            .imus
            .read(&self.plant, &self.winches, Header::default(), dt);
        self.ahead = Some(Ahead { t_ns, raw, before });
    }

    /// Readings taken ahead are not to be used: undo them.
    fn drop_ahead(&mut self) {
        if let Some(a) = self.ahead.take() {
            self.imus.undo_read(a.before);
        }
    }

    /// Take a winch command of the primary chain now ([`Self::apply_from`]).
    pub fn apply(&mut self, cmd: &WinchCmd, now_ns: u64) -> Result<(), Refusal> {
        self.apply_from(cmd, now_ns, Chain::Primary)
    }

    /// Take a winch command of `chain` now. Refused (and counted) when
    /// invalid, flagged fatal, out of order in its chain's stream, from a
    /// foreign publisher, or older than the command timeout; the drives
    /// then keep their previous set-points, and a braked drive starts
    /// counting good commands again.
    pub fn apply_from(&mut self, cmd: &WinchCmd, now_ns: u64, chain: Chain) -> Result<(), Refusal> {
        let checked = self.check_command(cmd, now_ns, chain);
        match checked {
            Ok(()) => self.apply_checked(cmd),
            Err(_) => self.winches.refused(),
        }
        checked
    }

    /// Check a winch command of `chain` without applying it: payload, then
    /// header against the chain's own stream (the order tracker advances on
    /// the allocator's own commands, degraded ones too), then the flag. A
    /// refusal is counted.
    pub fn check_command(
        &mut self,
        cmd: &WinchCmd,
        now_ns: u64,
        chain: Chain,
    ) -> Result<(), Refusal> {
        let max_age = self.winches.timeout_ns().max(1);
        let tracker = &mut self.last_cmd[chain.index()];
        let checked = cmd
            .validate(&self.ranges)
            .map_err(Refusal::Payload)
            .and_then(|()| {
                tracker
                    .check(&cmd.header, now_ns, max_age)
                    .map_err(Refusal::Header)
            })
            .and(match cmd.header.flags & FLAGS_FATAL {
                0 => Ok(()),
                _ => Err(Refusal::Flagged),
            });
        if checked.is_err() {
            self.counters.commands_rejected += 1;
        }
        checked
    }

    /// Apply a command [`Self::check_command`] accepted, at the plant's
    /// present time.
    pub fn apply_checked(&mut self, cmd: &WinchCmd) {
        self.drop_ahead();
        if cmd.header.flags & FLAG_PARK_BRAKE != 0 {
            let (len, ldot) = self
                .plant
                .cable_state(&self.plant.theta(), &self.plant.omega_p());
            self.winches.park(&len, &ldot, self.plant.time_ns());
        } else {
            self.winches.command(&cmd.tension, self.plant.time_ns());
        }
        self.counters.commands_applied += 1;
    }

    /// The raw readings and the truth at the present instant; `now_ns` is the
    /// time stamp they carry (CLOCK_MONOTONIC in the process, simulated time
    /// in the lockstep simulator).
    pub fn sample(&mut self, now_ns: u64) -> (RawHw, Truth) {
        let raw = self.sample_raw(now_ns);
        (raw, self.truth(raw.header))
    }

    /// The raw readings of the present instant alone (what the process
    /// publishes first); [`Self::truth`] with its header then gives the
    /// truth of the same instant, as long as the plant has not moved.
    pub fn sample_raw(&mut self, now_ns: u64) -> RawHw {
        let header = Header {
            seq: self.seq,
            cycle: self.cycle(),
            origin_ns: now_ns,
            stamp_ns: now_ns,
            epoch: self.epoch,
            flags: if self.winches.braked() {
                FLAG_BRAKED
            } else {
                0
            },
        };
        self.seq += 1;
        self.counters.samples += 1;
        self.last_header = header;
        let mut raw = match &self.ahead {
            Some(a) if a.t_ns == self.plant.time_ns() => RawHw { header, ..a.raw },
            _ => {
                self.drop_ahead();
                let dt = self.period_ns as f64 * 1e-9;
                self.imus.read(&self.plant, &self.winches, header, dt)
            }
        };
        self.ahead = None;
        if !self.faults.is_empty() {
            self.faults.apply(header.cycle, &mut raw);
        }
        raw
    }

    /// The heading source's sample, when the launch file gives the platform
    /// one (`sensors.heading.enabled`) and one is due now.
    pub fn heading_sample(&mut self) -> Option<HeadingSample> {
        let h = self.imus.heading(&self.plant, self.last_header);
        self.faults.heading(self.last_header.cycle, h)
    }

    /// The truth of the last read under `header`, however far the plant
    /// moved since (`truth_at_read`).
    pub fn truth_of_read(&mut self, header: Header) -> Truth {
        match self.truth_at_read {
            None => self.truth(header),
            Some(t) => Truth { header, ..t },
        }
    }

    /// Keeps the truth of the last read before the plant moves or takes a
    /// command (once per read).
    pub(crate) fn keep_truth_of_read(&mut self) {
        if self.truth_at_read.is_none() {
            self.truth_at_read = Some(self.truth(self.last_header));
        }
    }

    /// A read happened: its truth is the plant's present one.
    pub(crate) fn truth_is_present(&mut self) {
        self.truth_at_read = None;
    }

    /// The truth of the present instant under `header`.
    pub fn truth(&mut self, header: Header) -> Truth {
        let [gp, ap, go, ao] = self.imus.biases();
        let rt = self.plant.rotation().transpose();
        let diff = platform::v3(ap) - rt * platform::v3(ao);
        Truth {
            accel_bias_diff_p: platform::a3(&diff),
            gyro_bias_p: gp,
            accel_bias_p: ap,
            gyro_bias_o: go,
            accel_bias_o: ao,
            ..self.plant.truth(header, &self.winches)
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The winch drives.
    pub fn winches(&self) -> &WinchDrives {
        &self.winches
    }

    /// Counters.
    pub fn counters(&self) -> HardwareCounters {
        self.counters
    }

    /// The plant's state, to keep where it survives a restart of the process.
    pub fn snapshot(&self) -> PlantState {
        self.plant.state(&self.winches)
    }

    /// Brake the drives now, at the present cable lengths and tensions (what
    /// the drives do on a command timeout; called when the process is told
    /// to stop, e.g. its supervisor died). Returns whether they are braked.
    pub fn brake_now(&mut self) -> bool {
        self.drop_ahead();
        if self.winches.mode() != winch::WinchMode::Braked {
            let (len, ldot) = self
                .plant
                .cable_state(&self.plant.theta(), &self.plant.omega_p());
            self.winches.engage(&len, &ldot);
        }
        self.winches.braked()
    }

    /// The snapshot as the `hw/state` sample of `cycle`.
    pub fn snapshot_sample(&self, cycle: u64, now_ns: u64) -> PlantSnapshot {
        let s = self.snapshot();
        PlantSnapshot {
            header: Header {
                cycle,
                origin_ns: now_ns,
                stamp_ns: now_ns,
                epoch: self.epoch,
                ..Header::default()
            },
            t_ns: s.t_ns,
            theta: s.theta,
            omega_p: s.omega_p,
            setpoint: s.setpoint,
            applied: s.applied,
            hold_len: s.hold_len,
            hold_tension: s.hold_tension,
            braked: u32::from(s.braked),
            _pad: 0,
        }
    }

    /// Resume from a snapshot (the real platform does not reset when its
    /// driver restarts).
    pub fn restore(&mut self, s: &PlantState) {
        self.drop_ahead();
        self.plant.restore(s);
        self.winches.restore(s);
    }
}

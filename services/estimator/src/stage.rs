//! The estimator stage: `SenseSample` in, `EstState` out.

use nalgebra::{Matrix3, Vector3};
use platform::geometry::Geometry;
use platform::kinematics::{
    forward_kinematics, forward_kinematics_from, forward_kinematics_of, FkOptions, FkResult,
    LengthJacobian,
};
use platform::params::{ParamError, PlatformParams};
use platform::sensors::{ImuAxisSpec, SensorSpecs};
use platform::{a3, v3};
use shared_types::{
    EstState, Flags, Header, HeadingSample, Ranges, SenseSample, Validate, CH_ACCEL_O, CH_ACCEL_P,
    CH_ENCODER_0, CH_GYRO_O, CH_GYRO_P, FLAG_DEGRADED, FLAG_EST_INIT, FLAG_EST_PREDICT_ONLY,
    FLAG_FK_POOR, FLAG_SENSOR_FAULT,
};

use crate::accel_difference::AccelDifference;
use crate::attribution::{AccelAttribution, Attribution};
use crate::carrier::{CarrierEstimator, CarrierSettings, Tracker};
use crate::carrier_ekf::CarrierEkf;
use crate::config::{ConfigError, EstimatorConfig};
use crate::ekf::{AttitudeEkf, EkfNoise};

mod carrier_filter;
mod checks;
use crate::health::{EncoderGate, EncoderRate, HeadingWatch, PairMonitor};
use carrier_filter::carrier_noise;

/// A sensor with neither noise, bias, walk nor quantisation.
fn is_ideal(s: &ImuAxisSpec) -> bool {
    s.noise_density == 0.0
        && s.resolution == 0.0
        && s.bias_walk == 0.0
        && s.bias.iter().all(|&b| b == 0.0)
}

fn max_abs(v: &[f64; 3]) -> f64 {
    v.iter().fold(0.0, |m: f64, x| m.max(x.abs()))
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The estimator stage (see the crate docs for what it estimates and how).
#[derive(Debug, Clone)]
pub struct EstimatorStage {
    cfg: EstimatorConfig,
    geom: Geometry,
    ranges: Ranges,
    fk_opts: FkOptions,
    fk_cold_opts: FkOptions,
    ekf: AttitudeEkf,
    carrier: CarrierEstimator,
    /// The attitude of {O} in {S} and both IMUs' biases.
    carrier_ekf: CarrierEkf,
    /// The carrier IMU's mount and the joint centre, in {O} (m).
    carrier_imu_at: Vector3<f64>,
    joint_at: Vector3<f64>,
    /// The bias-corrected carrier rate of the previous cycle.
    prev_omega_o: Option<Vector3<f64>>,
    /// The accelerometers' bias difference.
    accel_diff: AccelDifference,
    /// Accelerometer readings the carrier filter gated out in a row, per
    /// accelerometer (platform, carrier).
    gated_run: [u32; 2],
    /// The accelerometers found faulty (`CH_ACCEL_*`).
    accel_faults: u32,
    /// The heading source's samples gated out for too long.
    heading_gated_fault: bool,
    /// The sensors left out in the last cycle (`EstState::sensor_faults`).
    sensor_faults: u32,
    sensor_fault_count: u32,
    /// The encoders' own relative rate.
    enc_rate: EncoderRate,
    /// The per-cable check of the encoders.
    enc_gate: EncoderGate,
    /// The two gyros against the encoders.
    gyro_mon: PairMonitor,
    /// The heading source's liveness.
    heading_watch: HeadingWatch,
    /// The platform has a heading source, and it states noise.
    heading_source: (bool, bool),
    /// While the gyros disagree: which of them jumped.
    attribution: Option<Attribution>,
    /// The gyros found to have jumped, left out from then on (`CH_GYRO_*`).
    gyro_out: u32,
    /// The two accelerometers against each other.
    accel_mon: PairMonitor,
    /// While they disagree: which of them jumped.
    accel_att: Option<AccelAttribution>,
    /// The accelerometers found to have jumped, left out from then on.
    accel_out: u32,
    /// This cycle's step is one period (no gap before it).
    one_step: bool,
    /// Cycles since the attitude filter was (re)initialised: the pairs of
    /// sensors are judged only after the start's transient.
    since_init: u32,
    /// Cycles the accelerometers are not judged for (the carrier's angular
    /// acceleration, and with it the lever arms', settles after a gyro's
    /// jump).
    accel_quiet: u32,
    /// The calibration the sensor stage removed (platform gyro, platform
    /// accelerometer, carrier gyro, carrier accelerometer): the published
    /// biases are it plus what the filters find left.
    calibration: [Vector3<f64>; 4],
    /// The newest heading sample not yet fused.
    heading: Option<HeadingSample>,
    /// The cycle of the last heading fused.
    heading_fused_cycle: Option<u64>,
    /// Heading samples gated out in a row.
    heading_gated: u32,
    epoch: u32,
    seq: u64,
    last_cycle: Option<u64>,
    initialised: bool,
    /// The last body-rate estimate (held while the platform gyro is invalid).
    omega_p: Vector3<f64>,
    /// Consecutive cycles without a forward-kinematics update.
    no_update_cycles: u32,
    /// Consecutive cycles without a valid platform and carrier gyro.
    no_rate_cycles: u32,
    /// Re-initialisations from forward kinematics after a start.
    reinits: u64,
    /// The platform gyro and carrier rate of the last cycle, if the
    /// platform gyro was valid (the start of the next integration step).
    prev_gyros: Option<(Vector3<f64>, Vector3<f64>)>,
    /// The last step's corrections, not yet made ([`Self::settle`]).
    pending: Option<Pending>,
}

/// What a step leaves to [`EstimatorStage::settle`]: the readings of the
/// carrier filter's corrections.
#[derive(Debug, Clone, Copy)]
struct Pending {
    cycle: u64,
    /// The carrier filter takes the accelerometers this cycle (it did not
    /// start from the carrier accelerometer's tilt in it, and the angular
    /// acceleration is known).
    accels: bool,
    accel_o: Option<Vector3<f64>>,
    accel_p: Option<Vector3<f64>>,
    omega_o: Vector3<f64>,
    alpha_o: Vector3<f64>,
}

impl EstimatorStage {
    /// A stage for `cfg`, the platform `platform` and the sensors `specs`
    /// (their effective values: all perfect when `specs.ideal`), publishing
    /// with `epoch`. Refuses a configuration that makes no sense.
    pub fn new(
        cfg: &EstimatorConfig,
        platform: &PlatformParams,
        specs: &SensorSpecs,
        epoch: u32,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        platform.validate()?;
        specs.validate()?;
        let sp = specs.effective();
        let geom = Geometry::new(platform);
        let ranges = Ranges::default();
        let fk_opts = FkOptions {
            max_iterations: cfg.fk_max_iterations,
            residual_tolerance: cfg.fk_residual_tol_m,
            ..FkOptions::default()
        };
        let fk_cold_opts = FkOptions {
            max_iterations: cfg.fk_max_iterations.saturating_mul(4),
            ..fk_opts
        };
        // The cable geometry must determine the attitude at home.
        let home = geom.cables(&Matrix3::identity()).len;
        let fk = forward_kinematics(&geom, &home, &Vector3::zeros(), &fk_cold_opts);
        if !(fk.converged && fk.theta.norm() < 1e-9) {
            return Err(ParamError::new(
                "platform.platform_anchors_p_m",
                "the four cables do not determine the attitude at home \
                 (forward kinematics is singular there)",
            )
            .into());
        }
        let pg = &sp.platform_gyro;
        let cg = &sp.carrier_gyro;
        let enc = &sp.encoder;
        // Initial bias uncertainty: the data sheet's bias (the carrier
        // gyro's bias enters the platform filter's bias too) plus the noise
        // floor of one second of averaging; 0 for ideal sensors.
        let sigma_b0 = max_abs(&pg.bias) + max_abs(&cg.bias) + pg.noise_density + pg.bias_walk;
        let noise = EkfNoise {
            rate_psd: pg.noise_density.powi(2) + cg.noise_density.powi(2),
            rate_quant_var: (pg.resolution.powi(2) + cg.resolution.powi(2)) / 12.0,
            bias_walk_psd: pg.bias_walk.powi(2),
            bias0_var: sigma_b0 * sigma_b0,
            length_var: enc.noise_m.powi(2) + enc.resolution_m.powi(2) / 12.0,
            hold_rate_var: cfg.hold_rate_sigma_rad_s.powi(2),
            bias_limit: cfg.bias_limit_rad_s,
            angle_limit: ranges.angle_max,
        };
        // the carrier gyro's per-sample variance: the tracker's r
        let gyro_o_var = cg.noise_density.powi(2) / cfg.dt_s + cg.resolution.powi(2) / 12.0;
        let tracker = Tracker::steady(cfg.carrier_jerk_psd, gyro_o_var, cfg.dt_s);
        let settings = CarrierSettings {
            tracker,
            force_tau_s: if is_ideal(&sp.carrier_accel) {
                0.0
            } else {
                cfg.carrier_accel_lp_tau_s
            },
        };
        let carrier_noise = carrier_noise(cfg, &sp, &platform.joint_o_m, tracker);
        // the encoders' attitude: its variance per axis at home, with a
        // floor for perfect encoders
        let fk_var = (noise.length_var * fk.sensitivity.diagonal().amax()).max(1e-14);
        let enc_rate =
            EncoderRate::new(cfg.encoder_rate_accel_psd, fk_var, cfg.dt_s).ok_or_else(|| {
                ParamError::new("estimator.encoder_rate_accel_psd", "makes no filter")
            })?;
        let per_sample = |a: &ImuAxisSpec| a.noise_density / cfg.dt_s.sqrt();
        // the accelerometers' difference: their noise, and the lever arms'
        // accelerations from the tracked angular acceleration
        let alpha_var = tracker.map_or(0.0, |t| t.alpha_var);
        let arms =
            v3(sp.carrier_imu_position_m).norm_squared() + v3(platform.joint_o_m).norm_squared();
        let accel_mon = PairMonitor::new(
            cfg.pair_check_tau_s,
            cfg.dt_s,
            per_sample(&sp.platform_accel),
            per_sample(&sp.carrier_accel),
            alpha_var * arms,
            cfg.accel_check_floor_mps2,
        );
        let gyro_mon = PairMonitor::new(
            cfg.pair_check_tau_s,
            cfg.dt_s,
            per_sample(pg),
            per_sample(cg),
            // an innovation's attitude noise, as a rate
            fk_var / (cfg.dt_s * cfg.dt_s),
            cfg.gyro_check_floor_rad_s,
        );
        Ok(EstimatorStage {
            cfg: cfg.clone(),
            geom,
            ranges,
            fk_opts,
            fk_cold_opts,
            ekf: AttitudeEkf::new(noise),
            carrier: CarrierEstimator::new(settings),
            carrier_ekf: CarrierEkf::new(carrier_noise),
            carrier_imu_at: v3(sp.carrier_imu_position_m),
            joint_at: v3(platform.joint_o_m),
            prev_omega_o: None,
            accel_diff: AccelDifference::new(cfg.accel_difference_tau_s),
            gated_run: [0; 2],
            accel_faults: 0,
            heading_gated_fault: false,
            sensor_faults: 0,
            sensor_fault_count: 0,
            enc_rate,
            enc_gate: EncoderGate::default(),
            gyro_mon,
            heading_watch: HeadingWatch::default(),
            heading_source: (sp.heading.enabled, sp.heading.noise_deg > 0.0),
            attribution: None,
            gyro_out: 0,
            accel_mon,
            accel_att: None,
            accel_out: 0,
            accel_quiet: 0,
            one_step: true,
            since_init: 0,
            calibration: [Vector3::zeros(); 4],
            heading: None,
            heading_fused_cycle: None,
            heading_gated: 0,
            epoch,
            seq: 0,
            last_cycle: None,
            initialised: false,
            omega_p: Vector3::zeros(),
            no_update_cycles: 0,
            no_rate_cycles: 0,
            reinits: 0,
            prev_gyros: None,
            pending: None,
        })
    }

    /// The sensor stage's offsets (`[sensor] gyro_p_offset, accel_p_offset,
    /// gyro_o_offset, accel_o_offset`), so that the published biases are
    /// the sensors' whole biases, comparable with a data sheet or a
    /// simulation (non-finite offsets are taken as 0).
    pub fn with_calibration(mut self, offsets: [[f64; 3]; 4]) -> Self {
        for (c, o) in self.calibration.iter_mut().zip(offsets) {
            *c = if o.iter().all(|x| x.is_finite()) {
                v3(o)
            } else {
                Vector3::zeros()
            };
        }
        self
    }

    /// A heading sample (`hw/heading`): fused in the corrections of the
    /// next step ([`Self::settle`]), if it is no older than
    /// `estimator.heading_timeout_s` then. An invalid one is dropped. The
    /// last step's corrections are made first, so a sample counts from the
    /// step after it whenever it is given.
    pub fn heading(&mut self, h: &HeadingSample) {
        self.settle();
        if h.validate(&self.ranges).is_ok() {
            self.heading_watch.seen(h.header.cycle, h.heading_rad);
            self.heading = Some(*h);
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// The epoch this stage publishes with.
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// Has the attitude filter been initialised from forward kinematics?
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// How often the filter was re-initialised from forward kinematics
    /// because its innovation exceeded `estimator.reinit_innovation_rad`.
    pub fn reinits(&self) -> u64 {
        self.reinits
    }

    /// The attitude filter (state and covariance), for diagnostics.
    pub fn ekf(&self) -> &AttitudeEkf {
        &self.ekf
    }

    /// The step length for an input of hardware cycle `cycle`.
    fn step_dt(&mut self, cycle: u64) -> f64 {
        let n = match self.last_cycle {
            Some(c) if cycle > c => (cycle - c).min(self.cfg.max_gap_cycles),
            // first sample, a repeated cycle or an upstream restart
            _ => 1,
        };
        self.last_cycle = Some(cycle);
        n as f64 * self.cfg.dt_s
    }

    /// One cycle. Never panics, never allocates, never outputs a
    /// non-finite number.
    ///
    /// The output is the platform filter's update and the carrier filter's
    /// predicted attitude with this cycle's gyro (its variances computed
    /// alone): what the controller acts on. The carrier filter's covariance
    /// propagation, its corrections by this cycle's accelerometers and
    /// heading, and the verdicts on the sensors' checks, are left to
    /// [`Self::settle`], which the process runs in the slack before the
    /// next sample; whatever is left then is made first here. Their effect
    /// is in the next cycle's output: the same filters, the same
    /// operations in the same order, one publish earlier.
    pub fn step(&mut self, s: &SenseSample, now_ns: u64) -> EstState {
        self.settle();
        let gap = self
            .last_cycle
            .is_some_and(|c| s.header.cycle > c.saturating_add(5) || s.header.cycle <= c);
        let dt = self.step_dt(s.header.cycle);
        let r = self.ranges;
        let usable = |bit: u32, v: &[f64; 3], max: f64| {
            (s.valid & bit != 0 && v.iter().all(|x| x.is_finite() && x.abs() <= max))
                .then(|| v3(*v))
        };
        let gyro_p = usable(CH_GYRO_P & !self.gyro_out, &s.gyro_p, r.gyro_max);
        let gyro_o = usable(CH_GYRO_O & !self.gyro_out, &s.gyro_o, r.gyro_max);
        let accel_o = usable(CH_ACCEL_O & !self.accel_out, &s.accel_o, r.accel_max);
        let accel_p = usable(CH_ACCEL_P & !self.accel_out, &s.accel_p, r.accel_max);
        let mut enc_usable = 0u32;
        for (i, &l) in s.cable_len.iter().enumerate() {
            if s.valid & (CH_ENCODER_0 << i) != 0
                && l.is_finite()
                && l > 0.0
                && l <= r.cable_len_max
            {
                enc_usable |= 1 << i;
            }
        }

        // the carrier's rate: its gyro, or, while that is out, the platform
        // gyro less the encoders' relative rate, rotated into {O} (as a
        // reading: the carrier filter takes its bias off again)
        // (the estimate's sines and cosines, taken once for R, J_p⁻¹, ...)
        let trig_prev = *self.ekf.trig();
        let stand_in = match (&gyro_o, &gyro_p) {
            (None, Some(g)) if self.initialised && self.enc_rate.ready() => {
                let w_rel = self.enc_rate.omega_p_at(&trig_prev);
                let w = trig_prev.rotation() * (g - self.ekf.bias() - w_rel)
                    + self.carrier_ekf.gyro_bias();
                finite3(&w).then_some(w)
            }
            _ => None,
        };
        let carrier_gyro = gyro_o.or(stand_in);
        // the carrier: its bias-corrected rate is needed by the platform
        // filter; its attitude is predicted with it
        // (the angular acceleration is differentiated from the raw gyro: a
        // bias estimate that moves must not enter it)
        self.carrier
            .step(carrier_gyro.as_ref(), accel_o.as_ref(), dt);
        let car = self.carrier.out();
        let omega_o = self.carrier_ekf.rate(&car.omega_o);
        if let Some(att) = self.attribution.as_mut() {
            let d = trig_prev.jp_inv() * self.gyro_mon.residual();
            att.predict(&d, &trig_prev.rotation(), &car.omega_o, dt);
        }
        let carrier_started = self.predict_carrier(
            &omega_o,
            &car.alpha_o,
            accel_o.as_ref(),
            carrier_gyro.is_none(),
            dt,
        );

        let mut flags: Flags = 0;
        // prediction (without the platform gyro, at the encoders' rate)
        if self.initialised {
            if gyro_p.is_none() && self.enc_rate.ready() {
                self.omega_p = self.enc_rate.omega_p_at(&trig_prev);
            }
            let gyros = gyro_p.as_ref().map(|g| (g, &omega_o));
            let prev = self.prev_gyros.as_ref().map(|(a, b)| (a, b));
            if !self.ekf.predict(gyros, prev, &self.omega_p, dt) {
                // cannot happen with validated inputs; start again from FK
                self.reset_filter();
            }
        }
        // measurement: each cable against the predicted attitude, then
        // forward kinematics of the cables that agree
        // (one cycle's prediction only: over a gap the prediction, not a
        // cable, is in doubt; the same holds for the gyros' check below)
        self.since_init = if self.initialised {
            self.since_init.saturating_add(1)
        } else {
            0
        };
        // the pairs are judged on one-period steps after the start's
        // transient (2 s: the platform pulled onto its reference at the
        // torque limit is where the prediction is least exact)
        let one_step = dt <= 1.5 * self.cfg.dt_s && self.since_init >= START_CYCLES;
        self.one_step = one_step;
        // the lengths at the predicted attitude: the cables' check, and
        // the first iteration of forward kinematics started there
        let prior = (self.initialised && enc_usable.count_ones() >= 3 && one_step)
            .then(|| LengthJacobian::at_trig(&self.geom, &self.ekf.theta(), self.ekf.trig()));
        let used = match &prior {
            Some(p) => enc_usable & !self.check_cables(&s.cable_len, enc_usable, p),
            None => enc_usable,
        };
        let (mut updated, mut fk_residual, mut fk_iterations) = (false, 0.0, 0);
        let (mut fk_theta, mut innovation) = (None, None);
        if used.count_ones() >= 3 && (self.initialised || used == 0xF) {
            let m = self.measure(&s.cable_len, used, prior.as_ref());
            (updated, fk_residual, fk_iterations) = (m.updated, m.residual, m.iterations);
            (fk_theta, innovation) = (m.theta, m.innovation);
            if !updated {
                flags |= FLAG_FK_POOR;
            }
        }
        if updated {
            self.no_update_cycles = 0;
        } else {
            flags |= FLAG_EST_PREDICT_ONLY;
            self.no_update_cycles = self.no_update_cycles.saturating_add(1);
        }
        self.enc_rate.step(fk_theta.as_ref(), dt, gap);
        // the body rate, at the updated attitude: the platform gyro's, or
        // the encoders' while it is out or the gyros disagree
        let gyro_rate = gyro_p.as_ref().map(|g| self.ekf.body_rate(g, &omega_o));
        let enc_rate = self
            .enc_rate
            .ready()
            .then(|| self.enc_rate.omega_p_at(self.ekf.trig()));
        let checkable = gyro_p.is_some() && gyro_o.is_some();
        self.check_gyros(innovation.filter(|_| checkable && one_step).as_ref(), dt);
        let w = match (gyro_rate, enc_rate) {
            (Some(_), Some(e)) if self.gyro_mon.disagree() => Some(e),
            (Some(g), _) => Some(g),
            (None, e) => e,
        };
        if let Some(w) = w.filter(finite3) {
            self.omega_p = w;
        }
        self.prev_gyros = gyro_p.map(|g| (g, omega_o));
        self.pending = Some(Pending {
            cycle: s.header.cycle,
            accels: !carrier_started && self.carrier.alpha_ready(),
            accel_o,
            accel_p,
            omega_o,
            alpha_o: car.alpha_o,
        });
        let heading_aided = self.heading_held(s.header.cycle);
        self.note_faults(s.valid, s.header.cycle);
        if self.sensor_faults != 0 {
            flags |= FLAG_SENSOR_FAULT;
        }
        // the rates: a gyro and its stand-in make one; none, no rate
        let have_rates = (gyro_p.is_some() || enc_rate.is_some()) && carrier_gyro.is_some();
        if have_rates {
            self.no_rate_cycles = 0;
        } else {
            self.no_rate_cycles = self.no_rate_cycles.saturating_add(1);
        }
        if !self.initialised {
            flags |= FLAG_EST_INIT;
        }
        let max = self.cfg.max_predict_cycles;
        if self.no_update_cycles > max || self.no_rate_cycles > max {
            flags |= FLAG_DEGRADED;
        }

        let theta_var = if self.initialised {
            self.ekf.theta_var()
        } else {
            Vector3::repeat(r.angle_max * r.angle_max)
        };
        let mut out = EstState {
            header: Header::default(),
            theta: a3(&self.ekf.theta()),
            omega_p: a3(&self.omega_p),
            gyro_bias_p: a3(&(self.ekf.bias() + self.calibration[0])),
            theta_var: a3(&theta_var),
            gyro_bias_o: a3(&(self.carrier_ekf.gyro_bias() + self.calibration[2])),
            accel_bias_diff_p: a3(&(self.accel_diff.value() + self.calibration[1]
                - self.rotation_po().transpose() * self.calibration[3])),
            theta_o_var: a3(&self.carrier_ekf.theta_var()),
            theta_o: a3(&self.carrier_ekf.theta()),
            omega_o: a3(&omega_o),
            alpha_o: a3(&car.alpha_o),
            specific_force_o: a3(&car.specific_force_o),
            fk_residual_m: if fk_residual.is_finite() {
                fk_residual
            } else {
                f64::MAX
            },
            fk_iterations,
            sensor_faults: self.sensor_faults,
            sensor_fault_count: self.sensor_fault_count,
            heading_aided: u32::from(heading_aided),
        };
        if sanitise(&mut out) {
            // a non-finite number got through: never publish it, and
            // start the filters afresh
            flags |= FLAG_DEGRADED;
            self.reset_filter();
            self.carrier_ekf.reset();
            self.omega_p = Vector3::zeros();
            self.pending = None;
        }
        out.header = Header::derived(&s.header, self.seq, self.epoch, now_ns, flags);
        self.seq = self.seq.wrapping_add(1);
        out
    }

    /// The last step's corrections, if not made yet: the carrier filter's
    /// covariance propagation ([`CarrierEkf::propagate_covariance`]), its
    /// accelerometer and heading updates, then the verdicts on the gyros
    /// and the accelerometers. Left out of the step so that its output
    /// does not wait for them; made at the latest by the next step (or
    /// heading sample) before anything else. Never panics, never
    /// allocates.
    pub fn settle(&mut self) {
        self.carrier_ekf.propagate_covariance();
        let Some(p) = self.pending.take() else { return };
        if p.accels {
            self.update_carrier(
                p.accel_o.as_ref(),
                p.accel_p.as_ref(),
                &p.omega_o,
                &p.alpha_o,
            );
        }
        self.fuse_heading(p.cycle);
        self.judge_gyros();
        self.judge_accels();
    }

    /// The encoder measurement: forward kinematics of the cables `used`
    /// (`1 << i`) from the estimate (again from home if the estimate led it
    /// astray), then the EKF update, or a (re)initialisation after a cold
    /// start or an innovation no motion within one step explains. `prior`:
    /// the lengths at the estimate, if the cables' check evaluated them.
    fn measure(
        &mut self,
        cable_len: &[f64; 4],
        used: u32,
        prior: Option<&LengthJacobian>,
    ) -> Measured {
        let r = self.ranges;
        let mask = [0, 1, 2, 3].map(|i| used & (1 << i) != 0);
        let fk_of = |theta0: &Vector3<f64>, opts: &FkOptions| {
            if used == 0xF {
                forward_kinematics(&self.geom, cable_len, theta0, opts)
            } else {
                forward_kinematics_of(&self.geom, cable_len, mask, theta0, opts)
            }
        };
        let mut updated = false;
        let (start, opts) = if self.initialised {
            (self.ekf.theta(), &self.fk_opts)
        } else {
            (Vector3::zeros(), &self.fk_cold_opts)
        };
        let in_workspace =
            |fk: &FkResult| fk.converged && fk.theta.iter().all(|a| a.abs() <= r.angle_max);
        let mut fk = match prior.filter(|p| p.theta == start) {
            Some(p) => forward_kinematics_from(&self.geom, cable_len, mask, p, opts),
            None => fk_of(&start, opts),
        };
        let mut iterations = fk.iterations;
        if !in_workspace(&fk) && self.initialised {
            // the estimate may have been led astray (e.g. by a bad gyro
            // reading): try again from home before giving up
            fk = fk_of(&Vector3::zeros(), &self.fk_cold_opts);
            iterations = iterations.saturating_add(fk.iterations);
        }
        let found = in_workspace(&fk);
        let mut innovation = None;
        if found {
            let nu = fk.theta - self.ekf.theta();
            let far = nu.amax() > self.cfg.reinit_innovation_rad;
            updated = if self.initialised && !far {
                innovation = Some(nu);
                self.ekf.update(&fk.theta, &fk.sensitivity)
            } else {
                // a cold start, or an innovation no motion within one
                // step explains: start again from the present data
                if self.initialised {
                    self.reinits = self.reinits.saturating_add(1);
                }
                self.initialised = self.ekf.init(&fk.theta, &fk.sensitivity);
                self.since_init = 0;
                self.enc_gate.reset();
                self.gyro_mon.restart();
                self.initialised
            };
        }
        Measured {
            updated,
            residual: fk.residual_rms,
            iterations,
            theta: found.then_some(fk.theta),
            innovation: innovation.filter(|_| updated),
        }
    }

    fn reset_filter(&mut self) {
        self.ekf = AttitudeEkf::new(*self.ekf.noise());
        self.initialised = false;
        self.prev_gyros = None;
    }

    /// The attitude of {P} in {O} as a rotation matrix, from the estimate.
    pub fn rotation_po(&self) -> Matrix3<f64> {
        self.ekf.trig().rotation()
    }
}

/// Cycles after the attitude filter's start before the sensors are judged
/// against each other.
const START_CYCLES: u32 = 2000;

/// What one encoder measurement gave.
struct Measured {
    /// The attitude filter took it (updated or re-initialised).
    updated: bool,
    /// RMS residual and iterations of forward kinematics.
    residual: f64,
    iterations: u32,
    /// The forward-kinematics attitude, if in the workspace.
    theta: Option<Vector3<f64>>,
    /// Its innovation against the prediction, when it updated the filter.
    innovation: Option<Vector3<f64>>,
}

/// Replace every non-finite number of `e` by 0; true if there was one.
fn sanitise(e: &mut EstState) -> bool {
    let mut bad = false;
    for v in [
        &mut e.theta,
        &mut e.omega_p,
        &mut e.gyro_bias_p,
        &mut e.gyro_bias_o,
        &mut e.accel_bias_diff_p,
        &mut e.theta_var,
        &mut e.theta_o_var,
        &mut e.theta_o,
        &mut e.omega_o,
        &mut e.alpha_o,
        &mut e.specific_force_o,
    ] {
        for x in v.iter_mut() {
            if !x.is_finite() {
                *x = 0.0;
                bad = true;
            }
        }
    }
    bad
}

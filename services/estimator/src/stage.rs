//! The estimator stage: `SenseSample` in, `EstState` out.

use nalgebra::{Matrix3, Vector3};
use platform::geometry::Geometry;
use platform::kinematics::{forward_kinematics, FkOptions, FkResult};
use platform::params::{ParamError, PlatformParams};
use platform::rotation::rotation;
use platform::sensors::{ImuAxisSpec, SensorSpecs};
use platform::{a3, v3};
use shared_types::{
    EstState, Flags, Header, Ranges, SenseSample, CH_ACCEL_O, CH_ENCODER_0, CH_GYRO_O, CH_GYRO_P,
    FLAG_DEGRADED, FLAG_EST_INIT, FLAG_EST_PREDICT_ONLY, FLAG_FK_POOR,
};

use crate::carrier::{CarrierEstimator, CarrierSettings};
use crate::config::{ConfigError, EstimatorConfig};
use crate::ekf::{AttitudeEkf, EkfNoise};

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
        let settings = CarrierSettings {
            alpha_tau_s: if is_ideal(cg) {
                0.0
            } else {
                cfg.carrier_accel_tau_s
            },
            force_tau_s: if is_ideal(&sp.carrier_accel) {
                0.0
            } else {
                cfg.carrier_accel_lp_tau_s
            },
            tilt_tau_s: if is_ideal(&sp.carrier_accel) {
                0.0
            } else {
                cfg.carrier_tilt_tau_s
            },
        };
        Ok(EstimatorStage {
            cfg: cfg.clone(),
            geom,
            ranges,
            fk_opts,
            fk_cold_opts,
            ekf: AttitudeEkf::new(noise),
            carrier: CarrierEstimator::new(settings),
            epoch,
            seq: 0,
            last_cycle: None,
            initialised: false,
            omega_p: Vector3::zeros(),
            no_update_cycles: 0,
            no_rate_cycles: 0,
            reinits: 0,
            prev_gyros: None,
        })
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
    pub fn step(&mut self, s: &SenseSample, now_ns: u64) -> EstState {
        let dt = self.step_dt(s.header.cycle);
        let r = self.ranges;
        let usable = |bit: u32, v: &[f64; 3], max: f64| {
            (s.valid & bit != 0 && v.iter().all(|x| x.is_finite() && x.abs() <= max))
                .then(|| v3(*v))
        };
        let gyro_p = usable(CH_GYRO_P, &s.gyro_p, r.gyro_max);
        let gyro_o = usable(CH_GYRO_O, &s.gyro_o, r.gyro_max);
        let accel_o = usable(CH_ACCEL_O, &s.accel_o, r.accel_max);
        let enc_ok = (0..4).all(|i| s.valid & (CH_ENCODER_0 << i) != 0)
            && s.cable_len
                .iter()
                .all(|&l| l.is_finite() && l > 0.0 && l <= r.cable_len_max);

        // the carrier: its rate is needed by the platform filter
        self.carrier.step(gyro_o.as_ref(), accel_o.as_ref(), dt);
        let car = self.carrier.out();
        let omega_o = car.omega_o;

        let mut flags: Flags = 0;
        // prediction
        if self.initialised {
            let gyros = gyro_p.as_ref().map(|g| (g, &omega_o));
            let prev = self.prev_gyros.as_ref().map(|(a, b)| (a, b));
            if !self.ekf.predict(gyros, prev, &self.omega_p, dt) {
                // cannot happen with validated inputs; start again from FK
                self.reset_filter();
            }
        }
        // measurement
        let (mut updated, mut fk_residual, mut fk_iterations) = (false, 0.0, 0);
        if enc_ok {
            (updated, fk_residual, fk_iterations) = self.measure(&s.cable_len);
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
        // the body rate, at the updated attitude
        if let Some(g) = &gyro_p {
            let w = self.ekf.body_rate(g, &omega_o);
            if finite3(&w) {
                self.omega_p = w;
            }
        }
        self.prev_gyros = gyro_p.map(|g| (g, omega_o));
        if gyro_p.is_some() && gyro_o.is_some() {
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
            gyro_bias_p: a3(&self.ekf.bias()),
            theta_var: a3(&theta_var),
            theta_o: a3(&car.theta_o),
            omega_o: a3(&omega_o),
            alpha_o: a3(&car.alpha_o),
            specific_force_o: a3(&car.specific_force_o),
            fk_residual_m: if fk_residual.is_finite() {
                fk_residual
            } else {
                f64::MAX
            },
            fk_iterations,
            _pad: 0,
        };
        if sanitise(&mut out) {
            // a non-finite number got through: never publish it, and
            // start the filters afresh
            flags |= FLAG_DEGRADED;
            self.reset_filter();
            self.omega_p = Vector3::zeros();
        }
        out.header = Header::derived(&s.header, self.seq, self.epoch, now_ns, flags);
        self.seq = self.seq.wrapping_add(1);
        out
    }

    /// The encoder measurement: forward kinematics from the estimate (again
    /// from home if the estimate led it astray), then the EKF update, or a
    /// (re)initialisation after a cold start or an innovation no motion
    /// within one step explains. Returns (updated, FK residual, FK
    /// iterations).
    fn measure(&mut self, cable_len: &[f64; 4]) -> (bool, f64, u32) {
        let r = self.ranges;
        let mut updated = false;
        let (start, opts) = if self.initialised {
            (self.ekf.theta(), &self.fk_opts)
        } else {
            (Vector3::zeros(), &self.fk_cold_opts)
        };
        let in_workspace =
            |fk: &FkResult| fk.converged && fk.theta.iter().all(|a| a.abs() <= r.angle_max);
        let mut fk = forward_kinematics(&self.geom, cable_len, &start, opts);
        let mut iterations = fk.iterations;
        if !in_workspace(&fk) && self.initialised {
            // the estimate may have been led astray (e.g. by a bad gyro
            // reading): try again from home before giving up
            fk = forward_kinematics(&self.geom, cable_len, &Vector3::zeros(), &self.fk_cold_opts);
            iterations = iterations.saturating_add(fk.iterations);
        }
        if in_workspace(&fk) {
            let far = (fk.theta - self.ekf.theta()).amax() > self.cfg.reinit_innovation_rad;
            updated = if self.initialised && !far {
                self.ekf.update(&fk.theta, &fk.sensitivity)
            } else {
                // a cold start, or an innovation no motion within one
                // step explains: start again from the present data
                if self.initialised {
                    self.reinits = self.reinits.saturating_add(1);
                }
                self.initialised = self.ekf.init(&fk.theta, &fk.sensitivity);
                self.initialised
            };
        }
        (updated, fk.residual_rms, iterations)
    }

    fn reset_filter(&mut self) {
        self.ekf = AttitudeEkf::new(*self.ekf.noise());
        self.initialised = false;
        self.prev_gyros = None;
    }

    /// The attitude of {P} in {O} as a rotation matrix, from the estimate.
    pub fn rotation_po(&self) -> Matrix3<f64> {
        rotation(&self.ekf.theta())
    }
}

/// Replace every non-finite number of `e` by 0; true if there was one.
fn sanitise(e: &mut EstState) -> bool {
    let mut bad = false;
    for v in [
        &mut e.theta,
        &mut e.omega_p,
        &mut e.gyro_bias_p,
        &mut e.theta_var,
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

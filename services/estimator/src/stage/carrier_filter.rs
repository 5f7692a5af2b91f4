//! The carrier filter's part of the estimator stage's cycle: its
//! prediction, the heading fusion and the accelerometer update, and its
//! noise figures from the data sheets.

use nalgebra::Vector3;
use platform::sensors::{ImuAxisSpec, SensorSpecs};
use shared_types::{CH_ACCEL_O, CH_ACCEL_P};

use super::{is_ideal, max_abs, EstimatorStage};
use crate::attribution::Attribution;
use crate::carrier::{tilt_of, Tracker};
use crate::carrier_ekf::{lever, CarrierNoise, Update};
use crate::config::EstimatorConfig;

impl EstimatorStage {
    /// The carrier filter's prediction over the step that ends now (its
    /// first tilt from the carrier accelerometer when it has none yet:
    /// true then, and that reading is not fused again).
    pub(super) fn predict_carrier(
        &mut self,
        omega_o: &Vector3<f64>,
        alpha_o: &Vector3<f64>,
        accel_o: Option<&Vector3<f64>>,
        held: bool,
        dt: f64,
    ) -> bool {
        let mut started = false;
        if self.carrier_ekf.is_initialised() {
            let w0 = self.prev_omega_o.unwrap_or(*omega_o);
            // the attitude: its covariance is propagated in `settle`
            self.carrier_ekf.predict_attitude(&w0, omega_o, dt, held);
            if let Some(att) = self.accel_att.as_mut() {
                att.predict(&w0, omega_o, dt, held, &self.accel_mon.residual());
            }
        } else if let Some(f) = accel_o {
            let l = lever(omega_o, alpha_o, &self.carrier_imu_at);
            if let Some((roll, pitch)) = tilt_of(&(f - l)) {
                self.carrier_ekf.init(roll, pitch);
                started = true;
            }
        }
        self.prev_omega_o = Some(*omega_o);
        started
    }

    /// The pending heading sample into the carrier filter, in the
    /// corrections of cycle `cycle`. A heading gated out
    /// `HEADING_STUCK_SAMPLES` times in a row (half a second at a
    /// compass's rate) marks the source faulty.
    pub(super) fn fuse_heading(&mut self, cycle: u64) {
        let timeout = self.heading_timeout_cycles();
        if let Some(h) = self.heading.take() {
            if cycle.saturating_sub(h.header.cycle) <= timeout {
                let var = h.sigma_rad * h.sigma_rad;
                let upd = self.carrier_ekf.update_heading(h.heading_rad, var);
                if let Some(att) = self.attribution.as_mut() {
                    if upd != Update::Invalid {
                        att.shadow.update_heading(h.heading_rad, var);
                        let gate = Attribution::GATES.1;
                        att.evidence(self.carrier_ekf.nis(), att.shadow.nis(), gate);
                    }
                }
                match upd {
                    Update::Fused => {
                        self.heading_fused_cycle = Some(cycle);
                        self.heading_gated = 0;
                        self.heading_gated_fault = false;
                    }
                    Update::Gated => {
                        self.heading_gated = self.heading_gated.saturating_add(1);
                        if self.heading_gated >= crate::health::HEADING_STUCK_SAMPLES {
                            self.heading_gated_fault = true;
                        }
                    }
                    Update::Invalid => {}
                }
            }
        }
    }

    /// Whether the yaw is held to a heading source at cycle `cycle`: one
    /// was fused within the timeout.
    pub(super) fn heading_held(&self, cycle: u64) -> bool {
        let timeout = self.heading_timeout_cycles();
        self.heading_fused_cycle
            .is_some_and(|c| cycle.saturating_sub(c) <= timeout)
    }

    /// `estimator.heading_timeout_s` in cycles.
    pub(super) fn heading_timeout_cycles(&self) -> u64 {
        (self.cfg.heading_timeout_s / self.cfg.dt_s).ceil() as u64
    }

    /// The accelerometers' updates of the carrier filter; a reading gated
    /// out for `estimator.max_predict_cycles` cycles in a row marks its
    /// channel faulty (until one is fused again).
    pub(super) fn update_carrier(
        &mut self,
        accel_o: Option<&Vector3<f64>>,
        accel_p: Option<&Vector3<f64>>,
        omega_o: &Vector3<f64>,
        alpha_o: &Vector3<f64>,
    ) {
        let (c, p) = (self.carrier_imu_at, self.joint_at);
        // the shadow of an attribution fuses the same readings with its
        // own rate
        let gate = Attribution::GATES.0;
        let shadow_rate = self.attribution.as_ref().map(|a| a.rate());
        let mut main_nis = [f64::NAN; 2];
        let upd_o = accel_o.map(|f| {
            let u = self.carrier_ekf.update_accel_o(f, omega_o, alpha_o, &c);
            main_nis[0] = self.carrier_ekf.nis();
            if let (Some(att), Some(w), false) =
                (self.attribution.as_mut(), shadow_rate, u == Update::Invalid)
            {
                att.shadow.update_accel_o(f, &w, alpha_o, &c);
                att.evidence(self.carrier_ekf.nis(), att.shadow.nis(), gate);
            }
            u
        });
        let r = self.rotation_po();
        // without the carrier accelerometer, the specific force's magnitude
        // from the platform's: R f_p less its lever arm, plus the carrier's
        let f_o_or_stand_in = accel_o.copied().or_else(|| {
            accel_p.map(|fp| r * fp - lever(omega_o, alpha_o, &p) + lever(omega_o, alpha_o, &c))
        });
        let upd_p = match (accel_p, f_o_or_stand_in.as_ref(), self.initialised) {
            (Some(fp), Some(fo), true) => {
                if accel_o.is_some() {
                    self.check_accels(fp, fo, &r, omega_o, alpha_o);
                }
                let u = self
                    .carrier_ekf
                    .update_accel_p(fp, &r, fo, omega_o, alpha_o, &c, &p);
                main_nis[1] = self.carrier_ekf.nis();
                if let (Some(att), Some(w), false) =
                    (self.attribution.as_mut(), shadow_rate, u == Update::Invalid)
                {
                    att.shadow.update_accel_p(fp, &r, fo, &w, alpha_o, &c, &p);
                    att.evidence(self.carrier_ekf.nis(), att.shadow.nis(), gate);
                }
                Some(u)
            }
            _ => None,
        };
        // the accelerometers' hypotheses fuse the readings, each with one
        // of them corrected
        if let (Some(att), Some(fp), Some(fo)) = (self.accel_att.as_mut(), accel_p, accel_o) {
            let [(fp0, fo0), (fp1, fo1)] = [0, 1].map(|i| att.corrected(i, fp, fo, &r));
            att.hyp[0].update_accel_o(&fo0, omega_o, alpha_o, &c);
            att.hyp[1].update_accel_o(&fo1, omega_o, alpha_o, &c);
            att.evidence(main_nis[0], gate);
            att.hyp[0].update_accel_p(&fp0, &r, &fo0, omega_o, alpha_o, &c, &p);
            att.hyp[1].update_accel_p(&fp1, &r, &fo1, omega_o, alpha_o, &c, &p);
            att.evidence(main_nis[1], gate);
        }
        let max = self.cfg.max_predict_cycles;
        for (i, (upd, ch)) in [(upd_p, CH_ACCEL_P), (upd_o, CH_ACCEL_O)]
            .into_iter()
            .enumerate()
        {
            match upd {
                Some(Update::Gated) => {
                    self.gated_run[i] = self.gated_run[i].saturating_add(1);
                    if self.gated_run[i] > max {
                        self.accel_faults |= ch;
                    }
                }
                Some(Update::Fused) => {
                    self.gated_run[i] = 0;
                    self.accel_faults &= !ch;
                }
                _ => {}
            }
        }
    }
}

/// The carrier filter's noise figures from the data sheets (`sp`, already
/// effective) and `[estimator]`; `joint` is the joint centre in {O},
/// `tracker` the angular-acceleration tracker (None: an exact gyro).
pub(super) fn carrier_noise(
    cfg: &EstimatorConfig,
    sp: &SensorSpecs,
    joint: &[f64; 3],
    tracker: Option<Tracker>,
) -> CarrierNoise {
    let (cg, ca, pa) = (&sp.carrier_gyro, &sp.carrier_accel, &sp.platform_accel);
    let dt = cfg.dt_s;
    let sample_var = |a: &ImuAxisSpec| a.noise_density.powi(2) / dt + a.resolution.powi(2) / 12.0;
    let ideal = is_ideal(ca) && is_ideal(pa);
    let horizontal_var = if ideal {
        0.0
    } else {
        cfg.horizontal_accel_sigma_mps2.powi(2)
    };
    // the lever arms' accelerations use the tracked angular acceleration:
    // its error enters each accelerometer's reading times the arm
    let alpha_var = tracker.map_or(0.0, |t| t.alpha_var);
    let arm2 = |c: &[f64; 3]| c.iter().map(|x| x * x).sum::<f64>();
    let bias0 = |given: f64, spec: &ImuAxisSpec| {
        if given > 0.0 {
            given * given
        } else {
            max_abs(&spec.bias).powi(2)
        }
    };
    // a floor under each accelerometer's variance: the model is exact only
    // to the lever arms' and the rate's rounding
    let floor = 1e-10;
    CarrierNoise {
        gyro_psd: cg.noise_density.powi(2) + cg.resolution.powi(2) * dt / 12.0,
        gyro_bias_walk_psd: cg.bias_walk.powi(2),
        accel_o_var: sample_var(ca) + alpha_var * arm2(&sp.carrier_imu_position_m) + floor,
        accel_p_var: sample_var(pa) + alpha_var * arm2(joint) + floor,
        horizontal_var,
        vertical_var: cfg.vertical_accel_sigma_mps2.powi(2),
        gyro_bias0_var: bias0(cfg.gyro_bias_sigma_rad_s, cg),
        accel_bias0_var: bias0(cfg.accel_bias_sigma_mps2, ca)
            .max(bias0(cfg.accel_bias_sigma_mps2, pa)),
        heading_var: sp.heading.noise_deg.to_radians().powi(2),
        yaw0_var: if sp.heading.enabled { 10.0 } else { 0.0 },
        // the first tilt may be read before the angular acceleration is
        // known: up to |c| · 1 rad/s² of lever-arm acceleration in it
        tilt0_var: arm2(&sp.carrier_imu_position_m) / (9.8 * 9.8),
        gyro_bias_limit: cfg.bias_limit_rad_s,
    }
}

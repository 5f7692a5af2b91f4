//! The estimator's checks of its sensors against each other (the cables
//! against the prediction, the two gyros, the two accelerometers), the
//! verdicts on which one jumped, and the set of sensors left out
//! (`docs/model.md`, "Sensor faults").

use nalgebra::{Matrix3, Vector3};
use platform::kinematics::LengthJacobian;
use shared_types::{
    CH_ACCEL_O, CH_ACCEL_P, CH_ALL, CH_GYRO_O, CH_GYRO_P, CH_HEADING, FAULT_ACCELS_DISAGREE,
    FAULT_GYROS_DISAGREE,
};

use super::EstimatorStage;
use crate::attribution::{AccelAttribution, Attribution, Verdict};

impl EstimatorStage {
    /// The cables (`1 << i` of `usable`) whose length is far from the one
    /// the predicted attitude gives (`prior`: the lengths and ∂l/∂θ there),
    /// while the others agree with it: an encoder that jumped, or stuck
    /// while the platform moves.
    pub(super) fn check_cables(
        &mut self,
        cable_len: &[f64; 4],
        usable: u32,
        prior: &LengthJacobian,
    ) -> u32 {
        let (len, a) = (prior.len, prior.a);
        let nu = nalgebra::Vector4::from(*cable_len) - len;
        let p_tt: Matrix3<f64> = self.ekf.covariance().fixed_view::<3, 3>(0, 0).into_owned();
        let apa = a * p_tt * a.transpose();
        let var = apa.diagonal().add_scalar(self.ekf.noise().length_var);
        self.enc_gate
            .check(&nu, &var, usable, self.cfg.max_predict_cycles)
    }

    /// The gyros against the encoders: the attitude filter's innovation
    /// (forward kinematics minus the gyros' prediction, `nu`, when both
    /// gyros were used) over a step `dt` is, on average, minus the gyros'
    /// rate error times `dt`, free of the lag a differentiated attitude
    /// would have. At the onset of a disagreement both filters learn their
    /// gyro bias afresh (one of them jumped, and its new bias is to be
    /// found).
    pub(super) fn check_gyros(&mut self, nu: Option<&Vector3<f64>>, dt: f64) {
        if self.cfg.pair_check_tau_s <= 0.0 {
            return;
        }
        let residual = nu.map(|n| -n / dt);
        if self.gyro_mon.step(residual.as_ref()) {
            // a gyro that jumped moves the lever arms' accelerations, and
            // with them the accelerometers' difference: that is explained;
            // its step is no angular acceleration (which would weigh in
            // the attribution as a lever arm's)
            self.forget_accel_disagreement();
            self.carrier.restart_rate();
            if self.carrier_ekf.is_initialised() {
                self.attribution = Some(Attribution::start(&self.carrier_ekf));
            } else {
                self.relearn_disagreement();
            }
        }
    }

    /// The platform filter's bias takes the gyros' disagreement (as far
    /// as twice the present one): they agree again, whichever jumped.
    pub(super) fn relearn_disagreement(&mut self) {
        self.ekf.relearn_bias(2.0 * self.gyro_mon.residual().amax());
    }

    /// Act on the attribution's verdict: the gyro that jumped is left out
    /// (its stand-in takes over; a carrier gyro's filter goes on from the
    /// copy that knew it jumped); undecided, the platform filter's bias
    /// takes the disagreement.
    pub(super) fn judge_gyros(&mut self) {
        let Some(att) = self.attribution else { return };
        match att.verdict() {
            Verdict::Pending => return,
            Verdict::Carrier => {
                self.carrier_ekf = att.shadow;
                self.gyro_out |= CH_GYRO_O;
                self.gyro_mon.resolve();
                self.carrier.restart_rate();
                self.forget_accel_disagreement();
                // the next prediction starts afresh: no step mixes the
                // gyro with its stand-in
                self.prev_gyros = None;
                self.prev_omega_o = None;
            }
            Verdict::Platform => {
                self.gyro_out |= CH_GYRO_P;
                self.gyro_mon.resolve();
                self.prev_gyros = None;
            }
            Verdict::Undecided => self.relearn_disagreement(),
        }
        self.attribution = None;
    }

    /// An accelerometers' disagreement that a gyro explains is dropped,
    /// and they are not judged until the angular acceleration has settled
    /// again (half a second: a few time constants of its tracker).
    pub(super) fn forget_accel_disagreement(&mut self) {
        self.accel_att = None;
        self.accel_mon.resolve();
        self.accel_quiet = 500;
    }

    /// Act on the accelerometers' attribution: the one that jumped is left
    /// out, and the carrier filter goes on from the copy that corrected it;
    /// undecided, both stay in and their difference is learnt again.
    pub(super) fn judge_accels(&mut self) {
        let Some(att) = self.accel_att else { return };
        // a gyro that jumped moves the lever arms' accelerations too: the
        // accelerometers are judged once the gyros agree
        let gyros_sound = !self.gyro_mon.disagree() && self.attribution.is_none();
        match att.verdict(gyros_sound && self.accel_mon.over_gate()) {
            Verdict::Pending => return,
            Verdict::Platform => {
                self.carrier_ekf = att.hyp[0];
                self.accel_out |= CH_ACCEL_P;
                self.accel_mon.resolve();
            }
            Verdict::Carrier => {
                self.carrier_ekf = att.hyp[1];
                self.accel_out |= CH_ACCEL_O;
                self.accel_mon.resolve();
            }
            Verdict::Undecided => {}
        }
        self.accel_att = None;
    }

    /// The accelerometers' difference against its learnt value: it learns
    /// only while they agree, and a step of it starts the attribution.
    pub(super) fn check_accels(
        &mut self,
        fp: &Vector3<f64>,
        fo: &Vector3<f64>,
        r: &Matrix3<f64>,
        omega_o: &Vector3<f64>,
        alpha_o: &Vector3<f64>,
    ) {
        let (c, p) = (self.carrier_imu_at, self.joint_at);
        let learn = !self.accel_mon.disagree() && self.accel_att.is_none();
        let residual =
            self.accel_diff
                .step(fp, fo, r, omega_o, alpha_o, &c, &p, self.cfg.dt_s, learn);
        // judged once the difference is known (a second of pairs)
        let judged =
            self.cfg.pair_check_tau_s > 0.0 && self.accel_diff.count() >= 1000 && self.one_step;
        self.accel_quiet = self.accel_quiet.saturating_sub(1);
        let gyros_sound =
            !self.gyro_mon.disagree() && self.attribution.is_none() && self.accel_quiet == 0;
        if self
            .accel_mon
            .step(residual.filter(|_| judged && gyros_sound).as_ref())
            && self.carrier_ekf.is_initialised()
        {
            self.accel_att = Some(AccelAttribution::start(&self.carrier_ekf));
        }
    }

    /// The sensors left out this cycle (`EstState::sensor_faults`), and
    /// the count of their onsets: the channels the sample marks invalid
    /// (`valid`), and those the checks and verdicts have found by now.
    pub(super) fn note_faults(&mut self, valid: u32, cycle: u64) {
        let timeout = self.heading_timeout_cycles();
        let (has_heading, noisy) = self.heading_source;
        let heading_fault = has_heading
            && (self.heading_gated_fault || self.heading_watch.faulty(cycle, timeout, noisy));
        let mut faults = (!valid & CH_ALL)
            | self.gyro_out
            | self.accel_out
            | self.accel_faults
            | (self.enc_gate.reported() << 4)
            | if heading_fault { CH_HEADING } else { 0 };
        if self.gyro_mon.disagree() {
            faults |= FAULT_GYROS_DISAGREE;
        }
        if self.accel_mon.disagree() {
            faults |= FAULT_ACCELS_DISAGREE;
        }
        let onsets = faults & !self.sensor_faults;
        self.sensor_fault_count = self.sensor_fault_count.saturating_add(onsets.count_ones());
        self.sensor_faults = faults;
    }
}

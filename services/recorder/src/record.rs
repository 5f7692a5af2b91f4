//! One trace row from the samples of one cycle: the same function serves
//! the lockstep simulator and the recorder of the process stack, so their
//! traces have the same meaning column by column.

use shared_types::{EstState, TorqueCmd, Truth, WinchCmd, PERIOD_NS};

use crate::trace::TraceRow;

/// The trace row of cycle `truth.header.cycle`. Tensions are those the
/// drives apply at the sample instant; torques and references are those
/// computed from this sample.
pub fn row(truth: &Truth, est: &EstState, torque: &TorqueCmd, cmd: &WinchCmd) -> TraceRow {
    let d = f64::to_degrees;
    TraceRow {
        t_s: truth.header.cycle as f64 * PERIOD_NS as f64 * 1e-9,
        alpha_d_deg: d(torque.theta_d[0]),
        beta_d_deg: d(torque.theta_d[1]),
        gamma_d_deg: d(torque.theta_d[2]),
        alpha_deg: d(truth.theta[0]),
        beta_deg: d(truth.theta[1]),
        gamma_deg: d(truth.theta[2]),
        alpha_est_deg: d(est.theta[0]),
        beta_est_deg: d(est.theta[1]),
        gamma_est_deg: d(est.theta[2]),
        wx_dps: d(truth.omega_p[0]),
        wy_dps: d(truth.omega_p[1]),
        wz_dps: d(truth.omega_p[2]),
        mx_nm: torque.torque_p[0],
        my_nm: torque.torque_p[1],
        mz_nm: torque.torque_p[2],
        t1_n: truth.tension[0],
        t2_n: truth.tension[1],
        t3_n: truth.tension[2],
        t4_n: truth.tension[3],
        mex_nm: truth.wave_torque_p[0],
        mey_nm: truth.wave_torque_p[1],
        mez_nm: truth.wave_torque_p[2],
        cam_alpha_s_deg: d(truth.theta_cam_s[0]),
        cam_beta_s_deg: d(truth.theta_cam_s[1]),
        cam_gamma_s_deg: d(truth.theta_cam_s[2]),
        cat_roll_deg: d(truth.theta_o[0]),
        cat_pitch_deg: d(truth.theta_o[1]),
        cat_yaw_deg: d(truth.theta_o[2]),
        cat_roll_est_deg: d(est.theta_o[0]),
        cat_pitch_est_deg: d(est.theta_o[1]),
        cat_yaw_est_deg: d(est.theta_o[2]),
        bgo_x_dps: d(truth.gyro_bias_o[0]),
        bgo_y_dps: d(truth.gyro_bias_o[1]),
        bgo_z_dps: d(truth.gyro_bias_o[2]),
        bgo_x_est_dps: d(est.gyro_bias_o[0]),
        bgo_y_est_dps: d(est.gyro_bias_o[1]),
        bgo_z_est_dps: d(est.gyro_bias_o[2]),
        bgp_x_dps: d(truth.gyro_bias_p[0]),
        bgp_y_dps: d(truth.gyro_bias_p[1]),
        bgp_z_dps: d(truth.gyro_bias_p[2]),
        bgp_x_est_dps: d(est.gyro_bias_p[0]),
        bgp_y_est_dps: d(est.gyro_bias_p[1]),
        bgp_z_est_dps: d(est.gyro_bias_p[2]),
        dab_x_mps2: truth.accel_bias_diff_p[0],
        dab_y_mps2: truth.accel_bias_diff_p[1],
        dab_x_est_mps2: est.accel_bias_diff_p[0],
        dab_y_est_mps2: est.accel_bias_diff_p[1],
        sensor_faults: f64::from(est.sensor_faults),
        sensor_fault_count: f64::from(est.sensor_fault_count),
        flags: cmd.header.flags | truth.header.flags,
    }
}

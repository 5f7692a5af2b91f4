//! The `ros2msg` definition of each sample: its fields after
//! `stillwater_msgs/Header header`, laid out as the `#[repr(C)]` struct,
//! each name with its SI unit and frame.

pub(super) const RAW_DEF: &str = "\
# /hw/raw: what the hardware reports every cycle, before calibration
float64[3] gyro_p_rad_s      # platform IMU gyro: absolute rate of {P}, in {P}
float64[3] accel_p_m_s2      # platform IMU accelerometer: specific force at the joint centre, in {P}
float64[3] gyro_o_rad_s      # carrier IMU gyro: rate of {O} relative to {S}, in {O}
float64[3] accel_o_m_s2      # carrier IMU accelerometer: specific force at O, in {O}
float64[4] cable_len_m       # winch encoders: the four cable lengths
float64[4] tension_meas_n    # winch load cells: the tension each drive applies
uint32 stale                 # channels (CH_* bits) whose sensor delivered no new reading
uint32 pad
";

pub(super) const HEADING_DEF: &str = "\
# /hw/heading: a heading source on the catamaran
float64 heading_rad          # yaw of {O} in {S}, Z-Y-X, in (-pi, pi]
float64 sigma_rad            # its 1-sigma uncertainty
";

pub(super) const TRUTH_DEF: &str = "\
# /hw/truth: the simulated plant's true state (no control stage reads it)
float64[3] theta_rad              # attitude of {P} relative to {O}, Z-Y-X Euler [alpha, beta, gamma]
float64[3] omega_p_rad_s          # body rate of {P} relative to {O}, in {P}
float64[3] theta_cam_s_rad        # the camera's attitude in {S}, Z-Y-X Euler
float64[3] theta_o_rad            # the catamaran's attitude in {S}, Z-Y-X Euler [roll, pitch, yaw]
float64[3] omega_o_rad_s          # rate of {O} in {S}, in {O}
float64[3] wave_torque_p_nm       # wave torque on the end-effector, in {P}
float64[4] tension_n              # tensions the drives apply
float64[3] gyro_bias_p_rad_s      # the sensors' present biases: platform gyro, in {P}
float64[3] accel_bias_p_m_s2      # platform accelerometer, in {P}
float64[3] gyro_bias_o_rad_s      # carrier gyro, in {O}
float64[3] accel_bias_o_m_s2      # carrier accelerometer, in {O}
float64[3] accel_bias_diff_p_m_s2 # their difference as the estimator sees it, in {P}
uint32 braked                     # non-zero while the drives are braked
uint32 pad
";

pub(super) const SENSE_DEF: &str = "\
# /sense/sample: calibrated, validated sensor readings
float64[3] gyro_p_rad_s      # absolute rate of {P}, in {P}
float64[3] accel_p_m_s2      # specific force at the joint centre, in {P}
float64[3] gyro_o_rad_s      # rate of {O} in {S}, in {O}
float64[3] accel_o_m_s2      # specific force at O, in {O}
float64[4] cable_len_m       # cable lengths
uint32 valid                 # per channel (CH_* bits): a cleared bit means do not use
uint32 pad
";

pub(super) const EST_DEF: &str = "\
# /est/state: the estimated state the controller acts on
float64[3] theta_rad              # attitude of {P} relative to {O}, Z-Y-X Euler [alpha, beta, gamma]
float64[3] omega_p_rad_s          # body rate of {P} relative to {O}, in {P}
float64[3] gyro_bias_p_rad_s      # platform gyro bias, in {P}
float64[3] gyro_bias_o_rad_s      # carrier gyro bias, in {O}
float64[3] accel_bias_diff_p_m_s2 # difference of the accelerometers' biases, in {P}
float64[3] theta_o_var_rad2       # variance of theta_o per axis
float64[3] theta_var_rad2         # variance of theta per axis
float64[3] theta_o_rad            # the catamaran's attitude in {S}, Z-Y-X Euler [roll, pitch, yaw]
float64[3] omega_o_rad_s          # rate of {O} in {S}, in {O}
float64[3] alpha_o_rad_s2         # angular acceleration of {O} in {S}, in {O}
float64[3] specific_force_o_m_s2  # specific force at O, in {O}
float64 fk_residual_m             # RMS residual of this cycle's forward kinematics
uint32 fk_iterations              # Gauss-Newton iterations it used
uint32 sensor_faults              # sensors left out (CH_* bits, CH_HEADING, FAULT_*)
uint32 sensor_fault_count         # onsets of a sensor fault since the start
uint32 heading_aided              # non-zero while yaw is held to a heading source
";

pub(super) const TORQUE_DEF: &str = "\
# /ctrl/torque: the torque the controller wants on the end-effector
float64[3] torque_p_nm       # desired cable torque about P, in {P}
float64[3] theta_rad         # the attitude estimate it was computed at
float64[3] theta_d_rad       # the reference attitude of this cycle
float64[3] omega_d_rad_s     # the rate command of this cycle, in {P}
float64[3] s1                # the law's (attitude) sliding variable after this cycle
float64[3] s2                # DIGFTSMC's rate sliding variable (rad/s)
uint32 controller            # 1 DIGFTSMC, 2 GFTSMC, 3 SMC
uint32 pad
";

pub(super) const CMD_DEF: &str = "\
# /hw/winch-cmd: the four tension set-points for the winch drives
float64[4] tension_n         # tension set-points
float64[3] torque_p_nm       # the torque they produce, in {P}, at the allocator's attitude
float64 lambda_n             # the tension distribution's null-space coefficient
";

pub(super) const STATE_DEF: &str = "\
# /hw/state: the plant's state after each cycle (what a restarted sim-hardware resumes from)
uint64 t_ns                  # plant time since the start of the scenario
float64[3] theta_rad         # attitude of {P} in {O}
float64[3] omega_p_rad_s     # body rate in {P}
float64[4] setpoint_n        # the drives' tension set-points
float64[4] applied_n         # the tensions the drives apply when driving
float64[4] hold_len_m        # the brake's held cable lengths
float64[4] hold_tension_n    # the brake's tensions at engagement
uint32 braked                # 1: the drives are braked
uint32 pad
";

pub(super) const OP_COMMAND_DEF: &str = "\
# /op/command: an operator's command to the controller
uint32 issuer_pid            # the issuing process
uint32 mode                  # OpMode code
float64[3] target_rad        # target attitude, Z-Y-X Euler, in the mode's frame (heading-follow: [tau_s, 0, 0])
float64 slew_rad_s           # slew-rate limit of this move (0: the launch file's)
";

pub(super) const OP_STATUS_DEF: &str = "\
# /op/status: the controller's answer to a command (command_seq its header.seq), or its 10 Hz status
uint64 command_seq           # the command answered (0: none)
uint32 issuer_pid
uint32 command_mode
float64[3] command_target_rad
float64 command_slew_rad_s
uint32 accepted              # 1 accepted, 0 refused
uint32 reason                # Refusal code when refused
uint32 state                 # PointingState in force
uint32 moving                # 1 while a target change blends in
float64[3] target_rad        # the target in force, in the frame of state
float64 slew_rad_s           # the slew-rate limit in force
float64 follow_tau_s         # the follow time constant in force
float64 sine_t0_s            # the time origin of track-sine in force
float64[3] reference_rad     # the last cycle's reference, relative to {O}
uint64 accepted_total
uint64 refused_total
uint32 heading               # world-hold's heading: 0 lock, 1 follow
uint32 pad
float64 frame_yaw_rad        # yaw of world-hold's frame {F} in {S}
";

pub(super) const STATS_DEF: &str = "\
# /diag/stats: one process's statistics, 10 Hz, cumulative since its start
uint32 process               # 1 sim-hardware, 2 sensor, 3 estimator, 4 controller, 5 allocator
uint32 pid
uint64 cycles
uint64 rejected
uint64 lost
uint64 deadline_misses
uint64 input_age_p99_ns
uint64 compute_p99_ns
uint64 compute_max_ns
uint64 heartbeat             # +1 per sample: a frozen value means a hung process
uint64 compute_p50_1s_ns     # over the last completed ~1 s
uint64 compute_p99_1s_ns
uint64 input_age_p99_1s_ns
";

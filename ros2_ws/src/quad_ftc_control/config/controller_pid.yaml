# Parameters of the `pid` baseline core (quad_ftc_control.baselines.pid.PIDParams): PX4's
# multicopter attitude cascade with PX4's default gains. Gains are in PX4's own units: the rate
# controller's output is PX4's normalised torque, which the core turns into N m with the torque of
# this vehicle's mixer at full deflection, (2 sqrt(2) l f_max, 2 sqrt(2) l f_max, 4 epsilon f_max)
# = (5.09, 5.09, 8.0) N m for the values below: what a PX4 gain means on PX4 (a fraction of the
# mixer's full deflection per unit error) it means here too. The module docstring derives it.
# Sources: PX4-Autopilot src/modules/mc_att_control/mc_att_control_params.c (attitude),
# src/modules/mc_rate_control/mc_rate_control_params.c (rate), src/modules/sensors/
# vehicle_angular_velocity/imu_gyro_parameters.yaml (gyro filters), RateControl.cpp (I factor).
controller:
  ros__parameters:
    # the vehicle, as the paper's controllers model it (Section 4; controller.yaml)
    arm_length: 0.225                        # l [m]
    yaw_coefficient: 0.25                    # epsilon [m]
    collective_thrust: 14.715                # hover of 1.5 kg: 1.5 * 9.81 [N]
    thrust_min: 0.0                          # [N]
    thrust_max: 8.0                          # [N], also PX4's CA_ROTOR*_CT (full-range thrust)
    q_desired_wxyz: [1.0, 0.0, 0.0, 0.0]     # q_d, Section 4
    reference_kind: constant                 # q_d(t) about q_desired_wxyz: constant | doublet | chirp
    #   (reference_amplitude, _start, _duration, _frequency_start/_end, _transition;
    #   quad_ftc_control.reference, docs/tracking.md)
    # attitude loop: MC_ROLL_P, MC_PITCH_P (6.5, PX4's long-standing default; the main branch,
    # which adds an attitude reference model, lowers it to 4.0), MC_YAW_P 2.8 [1/s]
    attitude_p: [6.5, 6.5, 2.8]
    yaw_weight: 0.4                          # MC_YAW_WEIGHT
    rate_max_deg: [220.0, 220.0, 200.0]      # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX
    # rate loop: MC_ROLLRATE_P/I/D, MC_PITCHRATE_P/I/D, MC_YAWRATE_P/I/D (MC_*RATE_K = 1,
    # MC_*RATE_FF = 0)
    rate_p: [0.15, 0.15, 0.2]
    rate_i: [0.2, 0.2, 0.1]
    rate_d: [0.003, 0.003, 0.0]
    rate_integrator_limit: [0.3, 0.3, 0.3]   # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM
    i_factor_rate_deg: 400.0                 # RateControl::updateIntegral's I reduction [deg/s]
    gyro_cutoff_hz: 40.0                     # IMU_GYRO_CUTOFF, 2nd-order Butterworth [Hz]
    dgyro_cutoff_hz: 20.0                    # IMU_DGYRO_CUTOFF, on the rate derivative [Hz]

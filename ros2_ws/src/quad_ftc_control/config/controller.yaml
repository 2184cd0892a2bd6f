# Default parameters of the controller node (ros2 run quad_ftc_control controller_node
#   --ros-args --params-file <this file>). Gains: the paper's Section 4. The parameters of the
#   registered controllers iifc, iifc_control_law, smc and oracle (ControllerParams); pid and indi
#   have their own files (controller_pid.yaml, controller_indi.yaml).
controller:
  ros__parameters:
    controller: iifc                   # a registered name (iifc, smc, oracle, ...) or module:Class
    inertia: [0.0134, 0.0131, 0.0254]  # model J [kg m^2]
    arm_length: 0.225                  # model l [m]
    yaw_coefficient: 0.25              # model epsilon [m]
    k_s: [2.2, 2.5, 4.0]               # K_s, eq. (52)
    gamma_s: [1.86, 1.86, 3.05]        # Gamma, eq. (58)
    rho0: 0.40                         # rho_0 [N m]
    sign_mode: boundary_layer          # sign (discontinuous) | boundary_layer
    boundary_layer_width: 0.05         # [rad/s]
    collective_thrust: 14.715          # hover of 1.5 kg: 1.5 * 9.81 [N]
    thrust_min: 0.0                    # [N]
    thrust_max: 8.0                    # [N]
    q_desired_wxyz: [1.0, 0.0, 0.0, 0.0]
    reference_kind: constant           # q_d(t) about q_desired_wxyz: constant | doublet | chirp
    #   (reference_amplitude, _start, _duration, _frequency_start/_end, _transition;
    #   quad_ftc_control.reference, docs/tracking.md)
    omega_desired: [0.0, 0.0, 0.0]     # [rad/s]
    observer_gamma: 1.0
    observer_c: 2.5
    observer_p: 1.0
    observer_m: 50.0
    observer_r0: 1.0
    observer_r_max: 1000000.0         # (written out: YAML 1.1 reads 1.0e6 as a string)
    lambda_hat_min: 0.05
    lambda_hat_max: 2.0
    frame_id: base_link
    diagnostics_period: 1.0            # [s] node clock
    telemetry_every: 1                 # control/*, observer/* for every n-th sample (1 = all)

# Default parameters of the plant node (ros2 run quad_ftc_sim plant_node --ros-args --params-file F).
# The paper's rig (Section 4) with ideal rotors and sensors; overlays: plant_rig.yaml, plant_ideal.yaml.
plant:
  ros__parameters:
    time_mode: lockstep          # lockstep (plant owns /clock) | realtime (wall-clock timers)
    control_rate: 500.0          # IMU / control rate [Hz]; must divide plant_rate
    duration: 0.0                # sim time to run [s]; 0 = forever
    wait_for_fault_schedule: true
    min_imu_subscribers: 1       # the launcher sets 2 when a recorder runs
    lockstep_resend_s: 0.5       # re-publish the IMU sample when unanswered this long [s wall]
    lockstep_timeout_s: 10.0     # then give up with an error naming the missing peer [s wall]
    startup_timeout_s: 60.0      # wait for schedule and matching at most this long [s wall]
    frame_id: base_link
    progress_period: 1.0         # log "progress t=..." every this many sim seconds
    # PlantParams (quad_ftc_sim.plant)
    inertia: [0.0134, 0.0131, 0.0254]        # J [kg m^2], Section 4
    arm_length: 0.225                        # l [m]
    yaw_coefficient: 0.25                    # epsilon [m]
    thrust_min: 0.0                          # [N]
    thrust_max: 8.0                          # [N]
    motor_time_constant: 0.0                 # rotor lag [s]; 0 = ideal
    thrust_coefficient: 5.84e-6              # k_f, f = k_f n^2 [N/(rad/s)^2]
    plant_rate: 1000.0                       # RK4 integration rate [Hz]
    initial_attitude_wxyz: [1.0, 0.0, 0.0, 0.0]
    initial_rate: [0.0, 0.0, 0.0]            # [rad/s], body
    initial_rotor_thrust: 3.67875            # hover of 1.5 kg: 1.5 * 9.81 / 4 [N]
    gyro_noise_density: 0.0                  # [rad/s/sqrt(Hz)]
    gyro_bias: [0.0, 0.0, 0.0]               # [rad/s]
    attitude_noise_std: 0.0                  # [rad] per axis
    disturbance_torque: [0.0, 0.0, 0.0]      # [N m]
    thrust_scale: [1.0, 1.0, 1.0, 1.0]       # actual / nominal thrust coefficient, per rotor
    gimbal_viscous_friction: [0.0, 0.0, 0.0] # b [N m s/rad] per body axis: tau = -b omega
    gimbal_coulomb_friction: [0.0, 0.0, 0.0] # c [N m] per body axis: tau = -c tanh(omega / 0.01 rad/s)
    seed: 0

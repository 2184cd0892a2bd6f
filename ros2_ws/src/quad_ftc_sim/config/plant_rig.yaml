# Plant profile `rig`: the non-idealities of a physical attitude rig, as an overlay on plant.yaml
#   --params-file plant.yaml --params-file plant_rig.yaml
# Each value and its source:
plant:
  ros__parameters:
    # first-order motor lag, spin-up / spin-down: PX4's Gazebo motor model (timeConstantUp 0.0125 s,
    # timeConstantDown 0.025 s); PX4 SIH uses 0.05 s.
    motor_time_constant: 0.0125              # [s]
    motor_time_constant_down: 0.025          # [s]
    # one control sample (2 ms at 500 Hz) of transport delay between controller and rotors, on top of
    # the zero-order hold
    command_delay_steps: 1
    # gyro white noise of a common MEMS IMU: InvenSense MPU-6000 rate noise spectral density
    # 0.005 deg/s/sqrt(Hz) = 8.73e-5 rad/s/sqrt(Hz)
    gyro_noise_density: 8.73e-5              # [rad/s/sqrt(Hz)]
    # residual gyro bias after calibration, ~0.1 deg/s
    gyro_bias: [0.0017, -0.0009, 0.0005]     # [rad/s]
    # attitude-estimate noise of an onboard attitude filter, 0.05 deg per axis
    attitude_noise_std: 8.7e-4               # [rad]
    # centre-of-gravity offset of 1 mm in x and y at hover thrust 14.715 N: tau = r x F
    disturbance_torque: [0.0147, -0.0147, 0.0]   # [N m]
    seed: 1

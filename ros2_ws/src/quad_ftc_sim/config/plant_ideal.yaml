# Plant profile `ideal`: no motor lag, no noise, no delay, control at the plant rate (1 kHz). Overlay on
# plant.yaml: --params-file plant.yaml --params-file plant_ideal.yaml (controller: controller.yaml).
plant:
  ros__parameters:
    control_rate: 1000.0                     # = plant_rate [Hz]
    motor_time_constant: 0.0
    command_delay_steps: 0
    gyro_noise_density: 0.0
    gyro_bias: [0.0, 0.0, 0.0]
    attitude_noise_std: 0.0
    disturbance_torque: [0.0, 0.0, 0.0]

# Overlay on plant.yaml: a less ideal rig (rotor lag, gyro noise and bias, attitude noise, a small
# CoG-offset torque). Load after plant.yaml: --params-file plant.yaml --params-file plant_realistic.yaml
plant:
  ros__parameters:
    motor_time_constant: 0.02                # [s]
    gyro_noise_density: 0.003                # [rad/s/sqrt(Hz)]
    gyro_bias: [0.002, -0.001, 0.0005]       # [rad/s]
    attitude_noise_std: 0.002                # [rad]
    disturbance_torque: [0.005, -0.003, 0.0] # [N m]
    seed: 1

# The calibration study's flight (docs/calibration.md): scenarios/sysid.yaml's chirps on a plant
# with known non-default parameters (the rig profile with slower motors, two steps of delay, rotors
# whose thrust coefficients are off by up to 4 %, 2.3 times its gyro noise, no CoG torque), the rig's
# controller profile with its actuator model at the plant's lag and delay (the paper's law rings
# on a two-step delay without it).
#   scripts/run_experiment.py calibration_study --out runs/calibration_study
#   scripts/calibrate.py --bag runs/calibration_study/iifc/bag --ignore-topic rotors/state \
#     --ignore-topic ground_truth/odometry --bounds command_delay_steps=0:4 --fit \
#     motor_time_constant,motor_time_constant_down,command_delay_steps,thrust_scale,\
#     gyro_noise_density,gyro_bias,attitude_noise_std
description: "Calibration study: chirps on a plant with known non-default parameters"
duration: 60.0
seed: 5
controllers: [iifc]
record: true
fault_schedule: {faults: []}
params_files:
  plant: [plant_rig.yaml]
  controller: [controller_rig.yaml]
nodes:
  plant:
    control_rate: 500.0
    plant_rate: 1000.0
    motor_time_constant: 0.02
    motor_time_constant_down: 0.04
    command_delay_steps: 2
    thrust_scale: [1.03, 0.96, 1.0, 1.02]
    disturbance_torque: [0.0, 0.0, 0.0]
    gyro_noise_density: 2.0e-4
  controller:
    q_desired_wxyz: [1.0, 0.0, 0.0, 0.0]
    reference_kind: chirp
    reference_amplitude: [0.0873, 0.0873, 0.0873]
    reference_start: [2.0, 21.0, 40.0]
    reference_duration: [18.0, 18.0, 18.0]
    reference_frequency_start: [0.2, 0.2, 0.2]
    reference_frequency_end: [3.0, 3.0, 3.0]
    reference_transition: 1.0
    actuator_time_constant: 0.02
    actuator_time_constant_down: 0.04
    actuator_delay_steps: 2
  injector:
    publish_rate: 50.0

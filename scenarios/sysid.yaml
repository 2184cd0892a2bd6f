# System identification flights: excitation a real rig flies to identify its plant, on the attitude
# reference of the paper's vehicle (Section 4: J, l, epsilon, the paper's gains), one axis after the
# other, then a loss-of-effectiveness step of rotor 3 while the attitude is held.
#   scripts/run_experiment.py sysid --jobs 2 --out runs/sysid
# The controllers track q_d(t), omega_d(t), omega_d'(t) (quad_ftc_control.reference; the paper's law
# through the omega_d terms of eqs. 52-58, docs/tracking.md), so the excitation reaches the plant as
# commanded and the recorded imu and rotors/thrust_cmd carry it; the report measures the error from
# q_d(t), not from the base attitude.
# Variants: smoothed doublets (10 deg, 4 s per axis: a step response each way) and linear chirps
# (5 deg, 0.2 -> 3 Hz over 18 s per axis: the frequency response up to about the rotors' band), on
# the ideal plant and on the rig profile (motor lag, delay, IMU noise: what a fit must recover).
description: "System identification: per-axis doublets or chirps on the attitude reference, then an LOE step (rotor 3 -> 0.9)"
duration: 70.0
seed: 0
controllers: [iifc]
record: true
fault_schedule:
  faults:
    - {rotor: 3, pattern: loe, start: 62.0, lambda: 0.9}
nodes:
  plant:
    control_rate: 500.0
    plant_rate: 1000.0
  controller:
    q_desired_wxyz: [1.0, 0.0, 0.0, 0.0]       # the base attitude the excitation turns about
  injector:
    publish_rate: 50.0
variants:
  doublets:                                    # roll at 2 s, pitch at 8 s, yaw at 14 s
    nodes:
      controller:
        reference_kind: doublet
        reference_amplitude: [0.1745, 0.1745, 0.1745]   # 10 deg [rad]
        reference_start: [2.0, 8.0, 14.0]               # [s]
        reference_duration: [4.0, 4.0, 4.0]             # +A for 2 s, then -A for 2 s [s]
        reference_transition: 0.3                       # minimum-jerk ramps [s]: peak 22 rad/s^2,
        #   within the rotor limits (a 0.1 s ramp would ask 200 rad/s^2 and saturate)
  chirps:                                      # roll 2-20 s, pitch 22-40 s, yaw 42-60 s
    nodes:
      controller: &chirps
        reference_kind: chirp
        reference_amplitude: [0.0873, 0.0873, 0.0873]   # 5 deg [rad]
        reference_start: [2.0, 22.0, 42.0]              # [s]
        reference_duration: [18.0, 18.0, 18.0]          # [s]
        reference_frequency_start: [0.2, 0.2, 0.2]      # [Hz]
        reference_frequency_end: [3.0, 3.0, 3.0]        # [Hz]
        reference_transition: 1.0                       # fade in and out [s]
  chirps_rig:                                  # the chirps on the rig profile (scenarios/paper.yaml's rig)
    seed: 1
    params_files:
      plant: [plant_rig.yaml]
      controller: [controller_rig.yaml]
    nodes:
      controller: *chirps                      # the chirps variant's excitation (a YAML alias)

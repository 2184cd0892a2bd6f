# Plant profile `paper_rig`: the rig fitted to the paper's published numbers (Table 1 for both
# controllers and the Section 4 swings), as an overlay on plant.yaml and plant_rig.yaml:
#   --params-file plant.yaml --params-file plant_rig.yaml --params-file plant_paper_rig.yaml
# From `scripts/calibrate.py --target paper` (scenarios/calibration/paper_target.yaml, seed 1, 30
# generations of 10, 2026-12-21 at 20369e1; runs/calibrate/paper/fit.json), values rounded to three
# digits. The closest fit within the ranges the spec allows, NOT the goal: 3 of the 12 Table 1 numbers
# within it (docs/results.md section 9 says which constraint blocks the rest). The rest of the rig
# profile (gyro noise and bias, attitude noise, CoG torque) is plant_rig.yaml's. Each value, its
# allowed range and why that range is physical:
plant:
  ros__parameters:
    # motor lag 98 / 197 ms (the fit: 7.9 x the rig's 12.5 / 25 ms, at the spec's bound of 8 x): the
    # slow end of hobby motors with large propellers (10-12 inch props spin up in 50-100 ms); the
    # fit wanted more, the range stops at 100 / 200 ms
    motor_time_constant: 0.0984              # [s]
    motor_time_constant_down: 0.197          # [s]
    # two control periods (4 ms) between controller and rotors: ESC update and attitude-filter
    # latency of a flight controller (allowed 0-14 ms)
    command_delay_steps: 2
    # gimbal bearing drag 0.0106 N m s/rad per axis (allowed 0-0.02) and 1.0e-3 N m of breakaway
    # torque (allowed 0-0.05): a 3-axis gimbal stand's bearings and cables
    gimbal_viscous_friction: [0.0106, 0.0106, 0.0106]    # [N m s/rad]
    gimbal_coulomb_friction: [0.00104, 0.00104, 0.00104] # [N m]
    # collective thrust of a 2.05 kg vehicle (1.37 x the profile's 1.5 kg; allowed 1.0-2.45 kg): the
    # paper gives J and l, not the mass. 2.05 * 9.81 / 4 N per rotor
    initial_rotor_thrust: 5.03               # [N]

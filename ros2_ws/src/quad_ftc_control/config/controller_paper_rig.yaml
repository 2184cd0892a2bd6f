# Controller settings for the `paper_rig` plant profile (plant_paper_rig.yaml), as an overlay on
# controller.yaml and controller_rig.yaml. The gains stay the paper's Section 4 values; what the fit
# (scripts/calibrate.py --target paper, runs/calibrate/paper/fit.json) set, rounded to three digits:
controller:
  ros__parameters:
    # The unit of the observer's gamma, which the paper leaves open: gamma = 1 in its unit is 1.11e-6
    # with thrust in newtons (the fit's unit scale, at the spec's bound of 1e-6: about millinewtons);
    # c is divided by the same scale, so c gamma = 2.5 >= 3/2 of Theorem 1 still holds. At this
    # gamma the observer needs tens of seconds to identify a fault (docs/results.md section 9).
    observer_gamma: 1.11e-6
    observer_c: 2.25e+6
    # the observer's actuator model: the paper_rig plant's motors and delay (the experimenter
    # knows them)
    actuator_time_constant: 0.0984           # [s]
    actuator_time_constant_down: 0.197       # [s]
    actuator_delay_steps: 2
    # the collective thrust of the 2.05 kg vehicle (4 x plant_paper_rig.yaml's initial_rotor_thrust)
    collective_thrust: 20.12                 # [N]
    # the paper writes sign(s); the fit took the narrowest boundary layer it was allowed (0.02-2
    # rad/s), where the sliding loop chatters on the 4 ms delay and 100-200 ms motors
    boundary_layer_width: 0.0206             # [rad/s]

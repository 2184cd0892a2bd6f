# Controller settings for the `rig` plant profile, as an overlay on controller.yaml. Gains stay the
# paper's; what changes and why (numbers in docs/results.md, tests in tests/test_rig_profile.py):
controller:
  ros__parameters:
    # Boundary layer: inside it the sliding loop has gain (Gamma + rho0/phi)/J. With phi = 0.05 rad/s
    # that is ~740 1/s, far above what 12.5/25 ms motor lag plus 3 ms of delay and hold allow: the
    # standard SMC rings after a fault and the slower spin-down rectifies it into a larger offset
    # (docs/results.md, section 3). phi = 0.2 rad/s (~290 1/s) settles.
    boundary_layer_width: 0.2                # [rad/s]
    # The observer's regressor from the thrust the rotors produce, through a model of their lag and
    # delay (the plant_rig.yaml values), instead of the command: with the command, the observer
    # (bandwidth ~1e4 1/s) reads the lag as lost effectiveness and the loop limit-cycles.
    observer_regressor: actuator_model
    actuator_time_constant: 0.0125           # [s] spin-up
    actuator_time_constant_down: 0.025       # [s] spin-down
    actuator_delay_steps: 1
    # Leakage toward 1 along the unobservable direction of lambda (null space of L diag(f)): bounds the
    # drift that noise and the CoG torque cause there, without touching the torque-level estimate.
    observer_null_leakage: 1.0               # [1/s]

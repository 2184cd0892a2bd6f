# Parameters of the `indi` baseline core (quad_ftc_control.baselines.indi.INDIParams):
# incremental nonlinear dynamic inversion, Smeur, Chu and de Croon, J. Guidance, Control, and
# Dynamics 39(3), 2016, as Paparazzi (sw/airborne/firmwares/rotorcraft/stabilization/
# stabilization_indi.c) and the Crazyflie (crazyflie-firmware src/modules/src/controller/
# controller_indi.c, controller_indi.h) implement it.
controller:
  ros__parameters:
    # the vehicle, as the paper's controllers model it (Section 4; controller.yaml): J and L give
    # the control effectiveness (torque per thrust L, angular acceleration per torque J^-1)
    inertia: [0.0134, 0.0131, 0.0254]        # J [kg m^2]
    arm_length: 0.225                        # l [m]
    yaw_coefficient: 0.25                    # epsilon [m]
    collective_thrust: 14.715                # hover of 1.5 kg: 1.5 * 9.81 [N]
    thrust_min: 0.0                          # [N]
    thrust_max: 8.0                          # [N]
    q_desired_wxyz: [1.0, 0.0, 0.0, 0.0]     # q_d, Section 4
    reference_kind: constant                 # q_d(t) about q_desired_wxyz: constant | doublet | chirp
    #   (reference_amplitude, _start, _duration, _frequency_start/_end, _transition;
    #   quad_ftc_control.reference, docs/tracking.md)
    # the synchronisation filter on the gyro derivative and on the actuator model's thrust:
    # STABILIZATION_INDI_FILT_CUTOFF, 8 Hz in Paparazzi (stabilization_indi.h default) and the
    # Crazyflie (controller_indi.h), a 2nd-order Butterworth (Butterworth2LowPass)
    filter_cutoff_hz: 8.0                    # [Hz]
    # outer loop, the Crazyflie's: rate_sp = K_att (attitude error), nu = K_rate (rate_sp - omega)
    attitude_gain: [5.0, 5.0, 5.0]           # STABILIZATION_INDI_REF_ERR_P/Q/R [1/s]
    rate_gain: [24.0, 24.0, 24.0]            # STABILIZATION_INDI_REF_RATE_P/Q/R [1/s]
    # first-order actuator model with delay (the iifc regressor's ActuatorModel), matched to the
    # plant's rotors: the default plant (plant.yaml) has ideal rotors. For the `rig` profile use
    # plant_rig.yaml's values: 0.0125 s up, 0.025 s down, 1 step of delay.
    actuator_time_constant: 0.0              # [s] spin-up; 0 = ideal
    actuator_time_constant_down: -1.0        # [s] spin-down; < 0 = same as spin-up
    actuator_delay_steps: 0                  # [control periods]

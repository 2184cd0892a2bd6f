# Robustness map of a single loss of effectiveness: every rotor, lambda from 0.05 to 1.0 (1.0 = the same
# flight without a fault, the reference), two onset times, every built-in controller (the paper's
# two, the baselines pid and indi, and the oracle that knows lambda), both plant profiles.
#   scripts/sweep.py loe_severity          (results: docs/results.md, section 5)
# The paper's 170 s are shortened around the fault, to fit the 2-core machine in minutes: the cases
# start at rest as the paper's do, the fault comes 1 s or 3 s in, and the flight ends 8 s after it
# (the success criterion's 5 s plus 3 s in which "for good" is judged). Table 1's windows are cut at
# the end: its regulating time (1 deg, 10 s horizon) becomes 'inf' past 8 s, its RMS window
# (fault + 5 .. 35 s) is fault + 5 .. 8 s.
description: "Single LOE on each rotor, lambda 0.05..1.0, onset 1 s / 3 s, every built-in controller, ideal and rig"
base_scenario: paper
duration: {after_last_fault: 8.0}
plant_profiles:
  ideal:                        # the installed defaults: no lag, no delay, no noise (seed-independent)
    params_files: {plant: [plant.yaml], controller: [controller.yaml]}
  rig:                          # as scenarios/paper.yaml's rig variant
    params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
# every built-in controller (tests/test_sweep_spec.py checks the list against the registry's);
# each takes from the profile's files the parameters its core declares, and its own params file
controllers:
  iifc: {controller: iifc}
  iifc_control_law: {controller: iifc_control_law}
  smc: {controller: smc}
  pid: {controller: pid}
  indi: {controller: indi}
  oracle: {controller: oracle}
fault:
  pattern: loe
  rotor: [1, 2, 3, 4]
  # 0.2 .. 1.0 in steps of 0.1, with 0.95 where the SMC's offset leaves the 1 deg band, and 0.1 and 0.05
  # (the observer's lambda_hat_min) where the proposed controller's transient passes 10 deg on the rig
  lambda: [0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0]
  onset_s: [1.0, 3.0]
seeds: [1, 2, 3, 4, 5]
success:
  max_error_deg: 10.0           # transient: the error angle after the fault stays below 10 deg
  recovery_band_deg: 1.0        # Table 1's regulating band; back inside it for good ...
  recovery_within_s: 5.0        # ... within 5 s (Section 4: "converges to 0 in less than 5 s")
  divergence_deg: 90.0
report: {compare: [iifc, smc]}

# Delay margin and loss map of every built-in controller across a link (issue 24, item 5): the link
# model of quad_ftc_common.link between plant and controller, in sim time, on both directions (IMU
# samples and thrust commands), headless on the sweep engine.
#   scripts/sweep.py link          (headless only: --through-ros is refused for a link block)
# The grid is sized to run in minutes on 2 cores (docs/sweeps.md: its case count and time).
# The faults are the paper's, eq. (63) (rotor 3 -> 0.9, then rotor 2 -> 0.8), shortened around them
# as loe_severity is: from rest, the first fault 1 s in, the second 3 s after it, the flight ending
# 8 s after the second (the success criterion's 5 s plus 3 s in which "for good" is judged). The
# paper's experiment, not a severity axis: what the link costs is read against the flight Table 1
# measures (loe_severity maps the severity). The SMC misses the 1 deg recovery band under these faults
# already without a link (its steady offset, docs/results.md section 6), so its delay margin is
# "none"; the report's transient margin (no divergence, max error below 10 deg) still shows how much
# delay its loop takes.
description: "eq. (63) shortened, link delay 0..20 ms one-way, jitter 0 / 0.5 ms, loss 0 / 10 / 20 %, every built-in controller, ideal and rig"
base_scenario: paper
duration: {after_last_fault: 8.0}
plant_profiles:
  ideal:                        # no lag, no delay, no noise: seed-dependent only through the link
    params_files: {plant: [plant.yaml], controller: [controller.yaml]}
  rig:                          # as scenarios/paper.yaml's rig variant
    params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
controllers:                    # every built-in controller, as loe_severity.yaml lists them
  iifc: {controller: iifc}
  iifc_control_law: {controller: iifc_control_law}
  smc: {controller: smc}
  pid: {controller: pid}
  indi: {controller: indi}
  oracle: {controller: oracle}
fault:
  pattern: loe
  rotor: [3]
  lambda: [0.9]
  onset_s: [1.0]
second_fault: {pattern: loe, rotor: [2], lambda: [0.8], after_s: [3.0]}
link:
  direction: both               # a HIL link carries both: the round trip is twice the delay
  # one-way [s], at the 500 Hz control rate (T = 2 ms) a round trip of 2 d holds each command
  # ceil(2 d / T) periods late: 1 ms steps are one period each up to 6 ms, then coarser to 20 ms
  delay_s: [0.0, 0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.008, 0.012, 0.020]
  # uniform, +-0.87 ms: needs a delay of at least 0.87 ms, so its grid starts at 1 ms
  jitter_s: [0.0, 0.0005]
  jitter_distribution: uniform
  loss: [0.0, 0.1, 0.2]         # per direction: a sample or its command lost
  loss_model: bernoulli
seeds: [1, 2]                   # the rig's noise and the link's draws
success:
  max_error_deg: 10.0
  recovery_band_deg: 1.0
  recovery_within_s: 5.0
  divergence_deg: 90.0
report: {compare: [iifc, smc]}

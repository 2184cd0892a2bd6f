# A few seconds of the rig for a quick check (and the launcher test): 5 deg initial roll error,
# a 10 % LOE on rotor 3 at 1 s, both controllers.
description: "Smoke test: 5 deg initial error, rotor 3 LOE 0.9 at 1 s, 2 s"
duration: 2.0
seed: 0
controllers: [iifc, smc]
record: true
fault_schedule:
  faults:
    - {rotor: 3, pattern: loe, start: 1.0, lambda: 0.9}
nodes:
  plant:
    initial_attitude_wxyz: [0.9990482215818578, 0.043619387365336, 0.0, 0.0]
    progress_period: 0.5

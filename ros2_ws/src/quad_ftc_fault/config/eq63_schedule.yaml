# The paper's fault scenario, eq. (63): rotor 3 keeps 90 % of its thrust from t = 80 s,
# rotor 2 keeps 80 % from t = 125 s (loss of effectiveness, f' = lambda f on the actual thrust).
# Format: quad_ftc_fault.faults (entries in ascending start order; unknown keys rejected).
faults:
  - {rotor: 3, pattern: loe, start: 80.0, lambda: 0.9}
  - {rotor: 2, pattern: loe, start: 125.0, lambda: 0.8}

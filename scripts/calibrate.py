#!/usr/bin/env python3
"""Fit the plant to a recorded flight: ``scripts/calibrate.py --bag BAG --fit a,b,c [--out DIR]
[--seed N] [--workers N] [--scheduler ADDRESS]`` (``--help`` for all options).

Sets up ``.venv`` and builds ``ros2_ws`` on first use, then runs
``quad_ftc_experiment.calibrate.command`` (the same as ``ros2 run quad_ftc_experiment calibrate``).
docs/calibration.md says what it fits and how.
"""

import sys

import bootstrap

# Guarded like scripts/sweep.py: the LocalCluster's worker processes are spawned, and a spawned
# process imports the parent's main module again (as __mp_main__); it must not start a second fit.
if __name__ == '__main__':
    bootstrap.bootstrap(__file__)

    from quad_ftc_experiment.calibrate.command import main

    sys.exit(main())

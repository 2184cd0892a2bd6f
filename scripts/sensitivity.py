#!/usr/bin/env python3
"""Global sensitivity of the Table 1 metrics to the rig's non-idealities: ``scripts/sensitivity.py
SPEC [--n N] [--workers N | --scheduler ADDRESS] [--out DIR] [--resume]``.

SPEC is a name in ``scenarios/sensitivity/`` (``rig_table1``) or a path. Sets up ``.venv`` and
builds ``ros2_ws`` on first use, then runs ``quad_ftc_experiment.sweep.sensitivity`` (the same as
``ros2 run quad_ftc_experiment sensitivity``).
"""

import sys

import bootstrap

# Guarded, as scripts/sweep.py is: the LocalCluster's spawned workers import the main module again.
if __name__ == '__main__':
    bootstrap.bootstrap(__file__)

    from quad_ftc_experiment.sweep.sensitivity import main

    sys.exit(main())

#!/usr/bin/env python3
"""Run an experiment: ``scripts/run_experiment.py SCENARIO [--controller iifc,smc] [--out DIR]
[--realtime] [--seed N] [--duration S] [--no-record]``.

SCENARIO is a name in ``scenarios/`` (``paper``: the paper's eq. (63), 170 s, both controllers;
``smoke``: a few seconds) or a path to a scenario YAML. Sets up ``.venv`` and builds ``ros2_ws``
on first use, then starts the nodes as separate processes (see ``scripts/hils/launcher.py``),
prints progress and a summary per controller, and the output directory at the end.
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))

from hils import env  # noqa: E402

env.bootstrap(__file__)

from hils import launcher  # noqa: E402

sys.exit(launcher.main())

#!/usr/bin/env python3
"""Run the whole test suite: ``scripts/run_tests.py [pytest args...]``.

Sets up ``.venv`` and builds ``ros2_ws`` on first use (see ``scripts/hils/env.py``), then runs
``pytest tests`` from the repository root with any extra arguments passed through (when
the arguments name test files or directories, those are run instead of ``tests``).
"""
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))

from hils import env  # noqa: E402

env.bootstrap(__file__)

import pytest  # noqa: E402  (only importable inside .venv)

os.chdir(ROOT)
args = sys.argv[1:]
# `pytest tests` unless the caller names test paths itself (e.g. run_tests.py tests/test_nodes.py -x)
if not any(not a.startswith('-') and Path(a.split('::')[0]).exists() for a in args):
    args = ['tests', *args]
sys.exit(pytest.main(args))

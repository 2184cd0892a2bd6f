"""Reading a user's YAML file with a one-line error: the shared rule of every spec loader (scenario
link files, sensitivity specs, calibration targets)."""

from __future__ import annotations

from pathlib import Path

import yaml


def named_spec(name_or_path: str, subdir: str) -> Path:
    """``name_or_path`` itself when it is a YAML path or an existing file, else
    ``scenarios/<subdir>/<name>.yaml``."""
    from quad_ftc_experiment.config import paths

    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        return path
    return paths.scenarios_dir() / subdir / f'{name_or_path}.yaml'


def load_yaml(path: Path, error: type[Exception], prefix: str = ''):
    """The document of ``path``; an unreadable file or invalid YAML raises ``error`` with one
    line: ``<prefix><path>: <what is wrong>``."""
    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise error(f'{prefix}{path}: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        raise error(f'{prefix}{path}: invalid YAML: {str(exc).splitlines()[0]}') from None

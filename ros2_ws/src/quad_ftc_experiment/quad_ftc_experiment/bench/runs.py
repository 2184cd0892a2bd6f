"""The bench's launcher runs: the paper scenario it flies and the ``run_experiment`` command line
(shared by the bench's parts, quad_ftc_experiment.bench.benchmark, and the link part,
quad_ftc_experiment.bench.link_latency)."""

from __future__ import annotations

from pathlib import Path
import signal

from quad_ftc_experiment.config import paths

# a launcher interrupted or out of time: Ctrl-C first (it stops its nodes), then harder
LAUNCHER_STOP_STEPS = ((signal.SIGINT, 30.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 3.0))
LAUNCHER_TIMEOUT_S = 1200.0


def paper_scenario(
    tmp: Path, rates_hz: tuple[float, float] | None = None, telemetry_every: int = 1
) -> Path:
    """The paper scenario (scenarios/paper.yaml) on its own profile, the ideal one: the file
    without its profile ``variants`` (those run the rig profile too). ``rates_hz``: (control,
    plant) rates instead of the paper's 500 / 1000 Hz (the 1 kHz part: 1000 / 2000);
    ``telemetry_every``: the controller's parameter of that name (1: every sample, as shipped)."""
    import yaml

    doc = yaml.safe_load((paths.scenarios_dir() / 'paper.yaml').read_text())
    doc.pop('variants', None)
    if telemetry_every != 1:
        doc.setdefault('nodes', {}).setdefault('controller', {})['telemetry_every'] = int(
            telemetry_every
        )
    name = 'paper_bench.yaml'
    if rates_hz is not None:
        plant = doc.setdefault('nodes', {}).setdefault('plant', {})
        plant['control_rate'], plant['plant_rate'] = (float(r) for r in rates_hz)
        name = f'paper_bench_{rates_hz[0]:g}hz.yaml'
    path = tmp / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def launcher_command(scenario: Path, out: Path, duration: float, extra: list) -> list[str]:
    """``run_experiment SCENARIO --duration D --out OUT --no-report EXTRA``."""
    return [
        str(paths.executable('quad_ftc_experiment', 'run_experiment')),
        str(scenario),
        '--duration',
        f'{duration:g}',
        '--out',
        str(out),
        '--no-report',
        *extra,
    ]

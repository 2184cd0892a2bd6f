"""The rig fitted to the paper's published numbers (``calibrate --target paper``): Table 1 for the
proposed controller and the standard SMC at once, and the swings the Section 4 text gives.

A target spec (``scenarios/calibration/<name>.yaml``, default ``paper_target``) holds

* ``sweep``: the flight every candidate flies (a sweep spec, docs/sweeps.md: the paper's eq. (63)
  faults, its controllers ``iifc`` (the proposed) and ``smc`` (the standard SMC), one plant
  profile);
* ``parameters``: what the fit varies, each a factor of the sensitivity spec (kind ``scale`` |
  ``integer`` | ``value``, ``sets``: which node parameters it sets, sweep/sensitivity.py) with a
  ``start`` and, with ``log: true``, searched in log10 (a scale over decades);
* ``seed``, ``generations``, ``popsize``: the search's defaults.

Each candidate flies the spec's flight headless (sweep.case.headless_flight) with both
controllers under the same noise draw, and its cost is the distance :func:`terms` defines: per
published number a normalised error e, 1 at the edge of the issue's goal (a factor 1.5 for MAX
and RMS, +-1.5 s about 3 s and +-3 s about 8 s for the regulating times, a finite time counted
from 10 s for ">10 s"); the Section 4 swings of the proposed controller count at half weight. The
cost is the weighted mean of e^2; the goal holds when every Table 1 term has |e| <= 1.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np
import yaml

from quad_ftc_experiment.analysis.metrics import EULER_AXES, PAPER_TABLE1
from quad_ftc_experiment.calibrate.parameters import CalibrationError

CONTROLLERS = {'proposed': 'iifc', 'standard SMC': 'smc'}  # Table 1 column -> sweep controller
# Table 1 (proposed, standard SMC) by this module's keys, from analysis.metrics.PAPER_TABLE1 (the
# one copy of the paper's numbers); None = ">10 s"
TABLE1_KEYS = {
    '1st MAX offset': 'max_offset_1_deg',
    '2nd MAX offset': 'max_offset_2_deg',
    '1st Regulating time': 'regulating_time_1_s',
    '2nd Regulating time': 'regulating_time_2_s',
    '1st RMS errors': 'rms_1_deg',
    '2nd RMS errors': 'rms_2_deg',
}
TABLE1 = {
    key: tuple(
        None if math.isinf(PAPER_TABLE1[name][row][0]) else PAPER_TABLE1[name][row][0]
        for name in CONTROLLERS.values()
    )
    for row, key in TABLE1_KEYS.items()
}
# Section 4, proposed controller: "the roll and pitch angle fluctuate about 8 deg while the yaw
# angle about 3 deg"; after the second fault "roll about 12, pitch about 20 and yaw about 4". Read
# as the largest |roll|, |pitch|, |yaw| of the attitude error in each fault's window. The text's
# "converges to 0 in less than 5 s" contradicts Table 1's ">10 s" for the second fault; Table 1
# is the target there.
SECTION4 = {1: (8.0, 8.0, 3.0), 2: (12.0, 20.0, 4.0)}
RATIO = 1.5  # the goal's factor on MAX and RMS
TIME_TOLERANCE = {3.0: 1.5, 8.0: 3.0}  # [s] the goal's band about each regulating time
LONG_TOLERANCE = 3.0  # [s] a finite regulating time t counts (10 - t) / this against ">10 s"
SETTLED_AFTER_HORIZON = 10.0 + 1.5  # [s] ">10 s" measured against a finite target
TEXT_WEIGHT = 0.5
DIVERGED_COST = 1e3  # a candidate whose state went non-finite
SPEC_KEYS = {'description', 'sweep', 'parameters', 'seed', 'generations', 'popsize'}


def spec_path(name_or_path: str) -> Path:
    from quad_ftc_experiment.config.yaml_file import named_spec

    return named_spec(name_or_path, 'calibration')


def _check_parameters(path: Path, raw) -> tuple[dict, dict]:
    """(factors for sensitivity.apply_factors, {name: (start, log)}), checked."""
    from quad_ftc_experiment.sweep.sensitivity import SensitivitySpecError, check_factors

    if not isinstance(raw, dict) or not raw:
        raise CalibrationError(f'{path}: parameters: a mapping of names to factors')
    bare, extra = {}, {}
    for name, p in raw.items():
        if not isinstance(p, dict) or 'start' not in p:
            raise CalibrationError(f'{path}: parameters.{name}: needs a start')
        p = dict(p)
        start, log = float(p.pop('start')), bool(p.pop('log', False))
        bare[name] = p
        extra[name] = (start, log)
    try:
        factors = check_factors(path, bare)
    except SensitivitySpecError as exc:
        raise CalibrationError(str(exc).replace('factors.', 'parameters.')) from None
    for name, (start, log) in extra.items():
        lo, hi = factors[name]['bounds']
        if not lo <= start <= hi:
            raise CalibrationError(
                f'{path}: parameters.{name}: start {start:g} is outside the bounds '
                f'[{lo:g}, {hi:g}]'
            )
        if log and lo <= 0:
            raise CalibrationError(f'{path}: parameters.{name}: log needs bounds > 0')
    return factors, extra


def _check_sets(path: Path, bases: dict, factors: dict, start: list) -> None:
    """Every parameter a factor sets exists (the candidates would fail on the workers, where a
    failure is an infinite cost, not an error), and the start is a valid configuration."""
    from quad_ftc_common.params import ParamError
    from quad_ftc_experiment.config.scenario import controller_core, core_parameters
    from quad_ftc_experiment.sweep.sensitivity import SensitivitySpecError, apply_factors

    for case in bases.values():
        try:
            params = apply_factors(case['parameters'], factors, start)
            core_parameters(params)
            controller_core(params)
        except SensitivitySpecError as exc:
            raise CalibrationError(f'{path}: {exc}'.replace('factors.', 'parameters.')) from None
        except ParamError as exc:
            raise CalibrationError(f'{path}: at the start: {exc}') from None


def load_target(name_or_path: str, out: Path) -> dict:
    """The checked target spec; its sweep spec is written to ``out/sweep_spec.yaml``."""
    from quad_ftc_experiment.config.yaml_file import load_yaml
    from quad_ftc_experiment.sweep.spec import SweepSpecError, generate_cases
    from quad_ftc_experiment.sweep.spec import load_spec as load_sweep_spec

    path = spec_path(name_or_path)
    doc = load_yaml(path, CalibrationError)
    required = {'sweep', 'parameters'}
    if not isinstance(doc, dict) or set(doc) - SPEC_KEYS or not required <= set(doc):
        raise CalibrationError(
            f'{path}: expected the keys {sorted(SPEC_KEYS)} (sweep, parameters)'
        )
    factors, extra = _check_parameters(path, doc['parameters'])
    out.mkdir(parents=True, exist_ok=True)
    sweep_file = out / 'sweep_spec.yaml'
    sweep_file.write_text(yaml.safe_dump(doc['sweep'], sort_keys=False))
    try:
        cases = generate_cases(load_sweep_spec(str(sweep_file)))
    except SweepSpecError as exc:
        raise CalibrationError(f'{path}: sweep: {exc}') from None
    bases = {}
    for case in cases:
        bases.setdefault(case['axes']['controller'], case)
    missing = sorted(set(CONTROLLERS.values()) - set(bases))
    if missing or len({c['axes']['profile'] for c in cases}) != 1:
        raise CalibrationError(
            f'{path}: sweep: needs the controllers iifc and smc and one plant profile'
        )
    for case in bases.values():
        if len(case['fault_schedule']['faults']) != 2:
            raise CalibrationError(
                f'{path}: sweep: needs two faults (eq. 63: fault and second_fault)'
            )
    _check_sets(path, bases, factors, [extra[n][0] for n in factors])
    return {
        'path': path,
        'text': path.read_text(),
        'factors': factors,
        'extra': extra,
        'bases': {k: bases[k] for k in CONTROLLERS.values()},
        'seed': int(doc.get('seed', 0)),
        'generations': int(doc.get('generations', 40)),
        'popsize': doc.get('popsize'),
    }


@dataclass
class Term:
    """One published number against the candidate's: e = 0 on target, |e| = 1 at the goal's
    edge."""

    label: str
    simulated: float
    target: float | None  # None: ">10 s"
    error: float
    weight: float
    table1: bool


def _ratio_error(simulated: float, target: float) -> float:
    return math.log(max(simulated, 1e-9) / target) / math.log(RATIO)


def _time_error(simulated: float, target: float | None) -> float:
    if target is None:  # ">10 s": 0 when not settled within the horizon
        return 0.0 if not math.isfinite(simulated) else (10.0 - simulated) / LONG_TOLERANCE
    t = simulated if math.isfinite(simulated) else SETTLED_AFTER_HORIZON
    return (t - target) / TIME_TOLERANCE[target]


def terms(measures: dict) -> list[Term]:
    """The distance's terms (module docstring) for ``{controller: measures}`` of
    :func:`flight_measures`."""
    out = []
    for column, name in CONTROLLERS.items():
        m = measures[name]
        for key, targets in TABLE1.items():
            target = targets[0 if column == 'proposed' else 1]
            if key.startswith('regulating'):
                e = _time_error(m[key], target)
            else:
                e = _ratio_error(m[key], target)
            out.append(Term(f'{column}: {key}', m[key], target, e, 1.0, True))
    m = measures[CONTROLLERS['proposed']]
    for k, swings in SECTION4.items():
        for axis, target in zip(EULER_AXES, swings):
            key = f'swing_{k}_{axis}_deg'
            e = _ratio_error(m[key], target)
            out.append(Term(f'proposed: {key} (Section 4)', m[key], target, e, TEXT_WEIGHT, False))
    return out


def distance(items: list[Term]) -> float:
    return sum(t.weight * t.error**2 for t in items) / sum(t.weight for t in items)


def flight_measures(flight: dict, case: dict) -> dict:
    """Table 1 of one flight (the report's definitions, analysis.metrics) and the per-axis
    maxima of each fault's window (``swing_<k>_<axis>_deg``)."""
    from quad_ftc_experiment.analysis import metrics
    from quad_ftc_experiment.sweep.case import desired_attitude, fault_times

    t = flight['t']
    q_d = desired_attitude(case['parameters']['controller'], t)
    e = metrics.error_quaternion_wxyz(flight['q_wxyz'], q_d)
    out = {}
    for row in metrics.table1_from_quat(t, e, fault_times(case)):
        key = TABLE1_KEYS[row.name]
        out[key] = row.value
        if key.startswith('max_offset'):  # 'max_offset_1_deg' -> 'swing_1_roll_deg', ...
            k = key.split('_')[2]
            for axis in EULER_AXES:
                out[f'swing_{k}_{axis}_deg'] = row.detail[axis]
    return out


class PaperObjective:
    """The engine's objective (calibrate.engine): coordinates are the parameters, log10 for the
    ``log`` ones; ``cost(x, None)`` flies both controllers."""

    integer_name = 'none'

    def __init__(self, target: dict):
        self.factors = target['factors']
        self.bases = target['bases']
        self.names = list(self.factors)
        self.log = np.array([target['extra'][n][1] for n in self.names])
        bounds = np.array([self.factors[n]['bounds'] for n in self.names], dtype=float)
        start = np.array([target['extra'][n][0] for n in self.names], dtype=float)
        self.lower = self.coordinates(bounds[:, 0])
        self.upper = self.coordinates(bounds[:, 1])
        self.start = self.coordinates(start)
        self.integers = [None]

    def coordinates(self, values) -> np.ndarray:
        v = np.asarray(values, dtype=float)
        return np.where(self.log, np.log10(np.where(self.log, v, 1.0)), v)

    def values(self, x) -> np.ndarray:
        """The parameters' values of coordinates ``x``."""
        x = np.asarray(x, dtype=float)
        return np.where(self.log, 10.0**x, x)

    def cases(self, x) -> dict:
        """{controller: the case with the candidate's parameters}."""
        from quad_ftc_experiment.sweep.sensitivity import apply_factors

        values = self.values(x)
        out = {}
        for name, base in self.bases.items():
            case = copy.deepcopy(base)
            case['parameters'] = apply_factors(base['parameters'], self.factors, values)
            out[name] = case
        return out

    def measures(self, x) -> dict | None:
        """{controller: flight_measures} of the candidate, None if a flight went non-finite."""
        from quad_ftc_experiment.sweep.case import Diverged, headless_flight

        out = {}
        for name, case in self.cases(x).items():
            try:
                flight, _ = headless_flight(case)
            except Diverged:
                return None
            out[name] = flight_measures(flight, case)
        return out

    def cost(self, x, integer=None) -> float:
        m = self.measures(x)
        return DIVERGED_COST if m is None else distance(terms(m))

    def node_values(self, x) -> dict:
        """{node: {parameter: value}} of every parameter the fit sets (the overlays' content),
        from the proposed controller's case (both cases share the plant)."""
        case = self.cases(x)[CONTROLLERS['proposed']]
        out: dict = {}
        for f in self.factors.values():
            for node, names in f['sets'].items():
                for written in names:
                    p = written.lstrip('/')
                    out.setdefault(node, {})[p] = case['parameters'][node][p]
        return out

    def flights(self, x) -> dict:
        """{controller: (flight arrays, case)} of the candidate (for the report's figures)."""
        from quad_ftc_experiment.sweep.case import headless_flight

        return {name: (headless_flight(case)[0], case) for name, case in self.cases(x).items()}


def fit_paper(target: dict, options, stream) -> dict:
    """The search (CMA-ES on the sweep engine, calibrate.engine) and its result: ``{x, cost,
    start_cost, sd, history, evaluations, engine}`` (``sd``: the final CMA-ES distribution's
    standard deviation per coordinate). ``options``: seed, workers, scheduler, generations,
    popsize, out, fresh."""
    from quad_ftc_experiment.calibrate import engine
    from quad_ftc_experiment.sweep.engine import engine as dask_engine

    objective = PaperObjective(target)
    key = engine.fingerprint(target['text'], options.seed, options.generations, options.popsize)
    search = None if options.fresh else engine.load_checkpoint(options.out, key)
    if search is None:
        search = engine.new_search(
            objective, options.seed, key, options.popsize, options.generations
        )
    elif stream is not None:
        print(f'calibrate: resuming at generation {search.generation}', file=stream)
    with dask_engine(options.workers, options.scheduler) as (client, description):
        if stream is not None:
            print(f'calibrate: engine: {description}', file=stream, flush=True)
        remote = engine.share(client, objective)
        start_cost = client.submit(engine.evaluate_cost, remote, objective.start, None).result()
        search = engine.run_generations(client, objective, remote, search, options.out, stream)
    x, cost = engine.best_points(objective, search)[None]
    if start_cost <= cost:  # (CMA-ES's best is among the points it drew, the start is not)
        x, cost = np.asarray(objective.start, dtype=float), start_cost
    es = search.strategies[None]
    sd = np.asarray(es.result.stds[: len(x)]) * (objective.upper - objective.lower)
    return {
        'objective': objective,
        'x': x,
        'cost': cost,
        'start_cost': start_cost,
        'sd': sd,
        'history': search.history,
        'evaluations': search.evaluations,
        'engine': description,
    }

"""Sweep specs (``scenarios/sweeps/<name>.yaml``) and the cases they generate. Pure: no Dask, no
ROS.

A spec describes a robustness map by files, like a scenario describes one run::

    description: text
    base_scenario: paper          # the scenario the cases start from (name in scenarios/ or a path
                                  #   relative to this file); its variants are not used
    duration: {after_last_fault: 12.0}   # sim time per case [s]: a number, or this long after the
                                  #   case's last fault onset
    plant_profiles:               # named plant (and controller-profile) settings
      ideal: {params_files: {plant: [plant.yaml], controller: [controller.yaml]}}
      rig:   {variant: rig}       # or a variant of the base scenario (its params_files and nodes)
    controllers:                  # named controller variants: controller parameter overrides;
      iifc: {controller: iifc}    #   each names a registered controller (iifc, smc, pid, indi,
      smc:  {controller: smc}     #   oracle, ... or module:Class); observer variants are more
                                  #   entries
    fault:                        # the first fault; every list is an axis, a scalar a single value
      pattern: [loe]              #   loe, loe_ramp, intermittent, stuck, float, hard_over
      rotor: [1, 2, 3, 4]
      lambda: {from: 0.2, to: 1.0, step: 0.1}   # effectiveness (loe, loe_ramp, intermittent)
      onset_s: [2.0, 6.0]
      # ramp_s (loe_ramp: lambda reached ramp_s after the onset), period_s, duty (intermittent),
      # level (hard_over: max | min) are single values
    second_fault:                 # optional, the same keys with after_s
                                  #   (onset = first onset + after_s)
      rotor: [2]
      lambda: [0.8]
      after_s: [10.0]
    actuator_model:               # optional: the controller's actuator model against the plant's
      time_constant_factor: [0.5, 1.0, 2.0]   # model lag = factor x the plant's motor lag
      shape: [up_down, symmetric]  # up_down: spin-up and spin-down scaled from the plant's;
                                   #   symmetric: model spin-down = model spin-up
      delay_offset_steps: [-1, 0, 1]   # model delay = the plant's command_delay_steps + offset
    link:                         # optional: a link between plant and controller (the link model
                                  #   of quad_ftc_common.link in sim time, run_closed_loop's link)
      direction: both             # which directions it impairs: both | imu | command
      delay_s: [0.0, 0.005, 0.010]   # one-way delay of each impaired direction [s]
      jitter_s: [0.0, 0.0005]     # the delay's standard deviation [s]
      jitter_distribution: uniform   # uniform | normal (single value)
      loss: [0.0, 0.1, 0.2]       # share of the messages lost, per impaired direction
      loss_model: bernoulli       # bernoulli | gilbert_elliott (bursts, mean burst_length)
      burst_length: 4.0           # gilbert_elliott: mean length of a burst of losses [messages]
      reorder: false              # let a later message overtake (single value)
    seeds: [1, 2, 3, 4, 5]        # plant noise seeds (and the link's draws)
    sampling: {mode: grid}        # the cartesian product; or {mode: random, cases: 400, seed: 7}:
                                  #   each axis drawn uniformly ({uniform: [lo, hi]} for lambda)
    metrics: [max_error_deg, recovery_time_s, saturated_fraction, pre_fault_error_deg,
              final_error_deg, table1]      # which metric columns to keep (default: all)
    success:                      # the criterion (defaults shown)
      max_error_deg: 10.0         # error angle after the first fault below this
      recovery_band_deg: 1.0      # back inside this band, for good,
      recovery_within_s: 10.0     # within this long after the last fault
      divergence_deg: 90.0        # status 'diverged' at this error angle (or a non-finite state)
    report: {compare: [iifc, smc]}   # the pair of controllers of the difference map

Rules that keep the table honest:

* The actuator-model axis applies to controller variants that use a model (``controller: iifc``
  with ``observer_regressor: actuator_model`` in their effective parameters); for the others (the
  SMC, the observer with the commanded thrust in its regressor) its columns are empty and the case
  is flown once, not once per model.
* The seed axis applies to noisy plant profiles only (``gyro_noise_density`` or
  ``attitude_noise_std`` > 0: the plant draws its noise, and nothing else, from the seed). A
  noise-free profile flies the same flight for every seed (``tests/test_sweep_spec.py`` checks it),
  so its cases are flown once with the first seed and say so (``seed_dependent`` false).
* A case carries every node's effective parameters (``scenario.effective_parameters`` of the base
  scenario with the case's settings), so a worker needs no file of this checkout; its ``case_id``
  is a hash of everything that determines its row, which makes ``--resume`` safe against an edited
  spec.
* The link axes (``direction``, ``delay_s``, ``jitter_s``, ``loss``, ``loss_model``) give
  the case columns ``link_direction``, ``link_delay_s``, ``link_jitter_s``, ``link_loss``,
  ``link_loss_model``. A (delay, jitter) pair whose jitter could make a delay negative (the link
  model refuses ``jitter_s`` above ``delay_s`` / sqrt(3) for uniform jitter, / 3.2 for normal)
  is left out of the grid; with no loss the loss model is ``none`` (the models fly the same
  flight then). The link draws from the case's seed (``quad_ftc_common.link.direction_seeds``,
  the link node's streams), so a link with jitter or loss makes every profile seed-dependent; a
  pure delay does not.
* Parameter *names* are checked here (one-line :class:`SweepSpecError`); parameter *values* are
  checked by the cores when a case is built, so a bad value fails its cases (status ``error`` with
  the core's message), not the sweep.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
import hashlib
import itertools
import json
import math
from pathlib import Path

import numpy as np
import yaml

from quad_ftc_common.link import JITTER_BOUND, JITTER_DISTRIBUTIONS, LinkParams
from quad_ftc_control import registry
from quad_ftc_experiment.config import paths, scenario

SPEC_KEYS = {
    'description',
    'base_scenario',
    'duration',
    'plant_profiles',
    'controllers',
    'fault',
    'second_fault',
    'actuator_model',
    'link',
    'seeds',
    'sampling',
    'metrics',
    'success',
    'report',
}
REQUIRED_KEYS = ('base_scenario', 'duration', 'plant_profiles', 'controllers', 'fault', 'seeds')
PROFILE_KEYS = {'description', 'variant', 'params_files', 'nodes'}
FAULT_AXES = ('pattern', 'rotor', 'lambda', 'onset_s')
SECOND_FAULT_AXES = ('pattern', 'rotor', 'lambda', 'after_s')
FAULT_OPTIONS = ('ramp_s', 'period_s', 'duty', 'level')  # single values, per fault
MODEL_AXES = ('time_constant_factor', 'shape', 'delay_offset_steps')
MODEL_SHAPES = ('up_down', 'symmetric')
LINK_KEYS = (
    'direction',
    'delay_s',
    'jitter_s',
    'jitter_distribution',
    'loss',
    'loss_model',
    'burst_length',
    'reorder',
)
LINK_AXES = ('direction', 'delay_s', 'jitter_s', 'loss', 'loss_model')  # the grid's link axes
LINK_COLUMNS = tuple(f'link_{axis}' for axis in LINK_AXES)  # their table columns, in order
LINK_DIRECTIONS = ('both', 'imu', 'command')
LINK_LOSS_MODELS = ('bernoulli', 'gilbert_elliott')
SEVERITY_PATTERNS = ('loe', 'loe_ramp', 'intermittent')  # the patterns lambda applies to
FAULT_PATTERNS = SEVERITY_PATTERNS + ('stuck', 'float', 'hard_over')
METRICS = (
    'max_error_deg',
    'recovery_time_s',
    'saturated_fraction',
    'pre_fault_error_deg',
    'final_error_deg',
    'table1',
)
SUCCESS_DEFAULTS = {
    'max_error_deg': 10.0,
    'recovery_band_deg': 1.0,
    'recovery_within_s': 10.0,
    'divergence_deg': 90.0,
}
# plant parameters through which the seed reaches a flight (quad_ftc_sim.plant.Plant.measure)
NOISE_PARAMETERS = ('gyro_noise_density', 'attitude_noise_std')


class SweepSpecError(ValueError):
    """A sweep spec is invalid; the message (one line) names the file, the key and what is
    accepted."""


@dataclass
class SweepSpec:
    """A validated spec; ``profiles`` maps a name to the base scenario with that profile
    applied."""

    name: str
    path: Path
    text: str
    description: str
    base: dict  # the loaded base scenario (scenario.load_scenario)
    duration: float | None  # fixed sim time [s], or None with after_last_fault_s
    after_last_fault_s: float | None
    profiles: dict  # name -> scenario dict (params_files, nodes, seed)
    controllers: dict  # name -> controller parameter overrides ('controller' too)
    fault: dict  # axis -> list of values; options -> value
    second_fault: dict | None
    actuator_model: dict | None
    link: dict | None  # 'points': (direction, delay, jitter, loss, loss model) per link case
    seeds: list
    sampling: dict
    metrics: list
    success: dict
    compare: list | None
    columns: list = field(default_factory=list)  # the table's axis columns, in order


# ----- small validators (every message one line, naming the file and the key) -------------------
def _fail(path: Path, what: str) -> SweepSpecError:
    return SweepSpecError(f'{path}: {what}')


def _number(
    path: Path,
    key: str,
    value,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(path, f'{key}={value!r} is not a finite number')
    x = float(value)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise _fail(path, f'{key}={value!r} must be {">" if lo_open else ">="} {lo:g}')
    if hi is not None and x > hi:
        raise _fail(path, f'{key}={value!r} must be <= {hi:g}')
    return x


def _integer(path: Path, key: str, value, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(path, f'{key}={value!r} is not an integer')
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        accepted = f'>= {lo}' if hi is None else f'in [{lo}, {hi}]'
        raise _fail(path, f'{key}={value!r} must be an integer {accepted}')
    return value


def grid_values(path: Path, key: str, raw) -> list:
    """An axis as a list: a list, a scalar (one value), or ``{from, to, step}`` (both ends
    included)."""
    if isinstance(raw, dict):
        if set(raw) != {'from', 'to', 'step'}:
            raise _fail(
                path, f'{key}: a range is {{from: a, to: b, step: s}}, got keys {sorted(raw)}'
            )
        a, b = _number(path, f'{key}.from', raw['from']), _number(path, f'{key}.to', raw['to'])
        step = _number(path, f'{key}.step', raw['step'], lo=0.0, lo_open=True)
        n = (b - a) / step
        if n < -1e-9 or abs(n - round(n)) > 1e-9:
            raise _fail(
                path,
                f'{key}: to - from = {b - a:g} is not a non-negative multiple of step {step:g}',
            )
        # rounded to 12 digits, so 0.2 + 3 * 0.1 is 0.5 and not 0.5000000000000001
        return [round(a + i * step, 12) for i in range(int(round(n)) + 1)]
    values = list(raw) if isinstance(raw, list) else [raw]
    if not values:
        raise _fail(path, f'{key}: an empty list')
    if len(set(map(json.dumps, values))) != len(values):
        raise _fail(path, f'{key}: a value appears twice in {values!r}')
    return values


def _uniform(raw) -> bool:
    return isinstance(raw, dict) and set(raw) == {'uniform'}


# ----- loading ----------------------------------------------------------------------------------
def spec_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') or p.exists():
        if not p.is_file():
            raise SweepSpecError(f'sweep spec {p} does not exist')
        return p.resolve()
    folder = paths.scenarios_dir() / 'sweeps'
    cand = folder / f'{name_or_path}.yaml'
    if not cand.is_file():
        known = sorted(x.stem for x in folder.glob('*.yaml'))
        raise SweepSpecError(
            f'unknown sweep spec {name_or_path!r}; known: '
            f'{", ".join(known) or "none"} (or give a path)'
        )
    return cand.resolve()


def _load_base(path: Path, raw) -> dict:
    if not isinstance(raw, str) or not raw:
        raise _fail(path, f'base_scenario={raw!r} must be a scenario name or a path')
    p = Path(raw)
    is_path = p.suffix in ('.yaml', '.yml') or '/' in raw
    target = str(p if p.is_absolute() else path.parent / p) if is_path else raw
    try:
        return scenario.load_scenario(target)
    except scenario.ScenarioError as exc:
        raise _fail(path, f'base_scenario: {exc}') from None


def _check_node_overrides(path: Path, where: str, nodes) -> dict:
    if nodes is None:
        return {}
    if not isinstance(nodes, dict) or set(nodes) - set(scenario.NODE_NAMES):
        raise _fail(
            path, f'{where}: nodes must map plant/controller/injector to parameter overrides'
        )
    for node, over in nodes.items():
        if over is None:
            continue
        if not isinstance(over, dict):
            raise _fail(path, f'{where}: nodes.{node} must be a mapping of parameters')
        unknown = sorted(set(over) - set(scenario.node_defaults(node)))
        if unknown:
            raise _fail(path, f'{where}: unknown {node} parameter(s) {unknown}')
    return {n: dict(v or {}) for n, v in nodes.items()}


def _load_profiles(path: Path, base: dict, raw) -> dict:
    if not isinstance(raw, dict) or not raw:
        raise _fail(
            path, 'plant_profiles must map names to {params_files, nodes} or {variant: NAME}'
        )
    base_variants = dict(scenario.scenario_variants(base)) if base.get('variants') else {}
    out = {}
    for name, prof in raw.items():
        prof = {} if prof is None else prof
        if not isinstance(prof, dict) or set(prof) - PROFILE_KEYS:
            raise _fail(path, f'plant_profiles.{name}: accepted keys {sorted(PROFILE_KEYS)}')
        sc = copy.deepcopy({k: v for k, v in base.items() if k != 'variants'})
        if 'variant' in prof:
            if prof['variant'] not in base_variants:
                raise _fail(
                    path,
                    f'plant_profiles.{name}: variant {prof["variant"]!r} is not one '
                    f"of the base scenario's "
                    f'({", ".join(base_variants) or "it has none"})',
                )
            sc = copy.deepcopy(base_variants[prof['variant']])
            sc.pop('variant_controllers', None)
        if 'params_files' in prof:
            try:
                sc['params_files'] = scenario.resolve_params_files(path, prof['params_files'])
            except scenario.ScenarioError as exc:
                raise SweepSpecError(f'{exc} (plant_profiles.{name})') from None
        overrides = _check_node_overrides(path, f'plant_profiles.{name}', prof.get('nodes'))
        for node, over in overrides.items():
            sc['nodes'][node] = {**(sc['nodes'].get(node) or {}), **over}
        # The profile files read once, here: their values become the lowest layer of the node
        # overrides (defaults < profile files < overrides, as effective_parameters layers them), so
        # building a case's parameters reads no file. (The one rule of run_overrides that asks
        # whether a value came from a file, the real-time observer_regressor, does not apply:
        # sweeps fly in lockstep.)
        sc['profile_files'] = copy.deepcopy(sc.get('params_files', {}))
        for node in scenario.NODE_NAMES:
            sc['nodes'][node] = {
                **scenario.profile_parameters(sc, node),
                **(sc['nodes'].get(node) or {}),
            }
        sc['params_files'] = {}
        sc['variant'] = name
        out[name] = sc
    return out


def _load_controllers(path: Path, raw) -> dict:
    if not isinstance(raw, dict) or not raw:
        raise _fail(
            path,
            'controllers must map names to controller parameter overrides, e.g. '
            '{iifc: {controller: iifc}, smc: {controller: smc}}',
        )
    out = {}
    for name, over in raw.items():
        if not isinstance(over, dict) or not isinstance(over.get('controller'), str):
            raise _fail(
                path,
                f'controllers.{name}: needs controller: {" | ".join(registry.names())} '
                f'(or module:Class) (got {over!r})',
            )
        try:
            known = set(scenario.node_defaults('controller', over['controller']))
        except registry.ControllerNotFound as exc:
            raise _fail(path, f'controllers.{name}: {exc}') from None
        unknown = sorted(set(over) - known)
        if unknown:
            raise _fail(path, f'controllers.{name}: unknown controller parameter(s) {unknown}')
        out[str(name)] = dict(over)
    return out


def _load_fault(path: Path, key: str, raw, axes: tuple, random_mode: bool) -> dict:
    if not isinstance(raw, dict):
        raise _fail(path, f'{key} must be a mapping of {", ".join(axes)}')
    unknown = sorted(set(raw) - set(axes) - set(FAULT_OPTIONS))
    if unknown:
        raise _fail(
            path, f'{key}: unknown key(s) {unknown}; accepted: {list(axes) + list(FAULT_OPTIONS)}'
        )
    timing = axes[-1]
    for need in ('rotor', timing):
        if need not in raw:
            raise _fail(path, f'{key}: {need} is required')
    out = {'pattern': grid_values(path, f'{key}.pattern', raw.get('pattern', 'loe'))}
    for p in out['pattern']:
        if p not in FAULT_PATTERNS:
            raise _fail(path, f'{key}.pattern: {p!r} is not one of {", ".join(FAULT_PATTERNS)}')
    out['rotor'] = [
        _integer(path, f'{key}.rotor', r, 1, 4)
        for r in grid_values(path, f'{key}.rotor', raw['rotor'])
    ]
    severity = any(p in SEVERITY_PATTERNS for p in out['pattern'])
    if severity and 'lambda' not in raw:
        raise _fail(path, f'{key}: lambda is required for the pattern(s) {out["pattern"]}')
    if 'lambda' in raw:
        if _uniform(raw['lambda']):
            if not random_mode:
                raise _fail(
                    path, f'{key}.lambda: {{uniform: [lo, hi]}} needs sampling mode random'
                )
            lo_hi = raw['lambda']['uniform']
            if not (isinstance(lo_hi, list) and len(lo_hi) == 2):
                raise _fail(path, f'{key}.lambda.uniform must be [lo, hi]')
            lo = _number(path, f'{key}.lambda.uniform[0]', lo_hi[0], lo=0.0, hi=1.0, lo_open=True)
            hi = _number(path, f'{key}.lambda.uniform[1]', lo_hi[1], lo=0.0, hi=1.0, lo_open=True)
            if hi < lo:
                raise _fail(path, f'{key}.lambda.uniform: [{lo:g}, {hi:g}] is empty')
            out['lambda'] = {'uniform': [lo, hi]}
        else:
            out['lambda'] = [
                _number(path, f'{key}.lambda', x, lo=0.0, hi=1.0, lo_open=True)
                for x in grid_values(path, f'{key}.lambda', raw['lambda'])
            ]
    out[timing] = [
        _number(path, f'{key}.{timing}', x, lo=0.0, lo_open=timing == 'after_s')
        for x in grid_values(path, f'{key}.{timing}', raw[timing])
    ]
    if 'loe_ramp' in out['pattern']:
        out['ramp_s'] = _number(
            path, f'{key}.ramp_s', raw.get('ramp_s', 1.0), lo=0.0, lo_open=True
        )
    if 'intermittent' in out['pattern']:
        out['period_s'] = _number(
            path, f'{key}.period_s', raw.get('period_s', 0.5), lo=0.0, lo_open=True
        )
        out['duty'] = _number(
            path, f'{key}.duty', raw.get('duty', 0.5), lo=0.0, hi=1.0, lo_open=True
        )
    if 'hard_over' in out['pattern']:
        if raw.get('level', 'max') not in ('max', 'min'):
            raise _fail(path, f'{key}.level={raw.get("level")!r} must be max or min')
        out['level'] = raw.get('level', 'max')
    return out


def _load_model(path: Path, raw) -> dict | None:
    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) - set(MODEL_AXES):
        raise _fail(path, f'actuator_model: accepted keys {list(MODEL_AXES)}')
    factors = grid_values(
        path, 'actuator_model.time_constant_factor', raw.get('time_constant_factor', 1.0)
    )
    offsets = grid_values(
        path, 'actuator_model.delay_offset_steps', raw.get('delay_offset_steps', 0)
    )
    out = {
        'time_constant_factor': [
            _number(path, 'actuator_model.time_constant_factor', x, lo=0.0) for x in factors
        ],
        'shape': grid_values(path, 'actuator_model.shape', raw.get('shape', 'up_down')),
        'delay_offset_steps': [
            _integer(path, 'actuator_model.delay_offset_steps', x, -100, 100) for x in offsets
        ],
    }
    for s in out['shape']:
        if s not in MODEL_SHAPES:
            raise _fail(
                path, f'actuator_model.shape: {s!r} is not one of {", ".join(MODEL_SHAPES)}'
            )
    return out


def _link_axis(path: Path, raw: dict, key: str, default, check) -> list:
    """One link axis as a list, each value passed through ``check(key, value)``."""
    return [
        check(f'link.{key}', x) for x in grid_values(path, f'link.{key}', raw.get(key, default))
    ]


def _link_choice(path: Path, accepted: tuple):
    def check(key, value):
        if value not in accepted:
            raise _fail(path, f'{key}: {value!r} is not one of {", ".join(accepted)}')
        return value

    return check


def _load_link(path: Path, raw) -> dict | None:
    """The link block: its axes, its single options, and ``points``, the grid of (direction,
    delay, jitter, loss, loss model) left once the pairs the link model refuses are out."""
    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) - set(LINK_KEYS):
        raise _fail(path, f'link: accepted keys {list(LINK_KEYS)}')
    distribution = raw.get('jitter_distribution', 'uniform')
    _link_choice(path, JITTER_DISTRIBUTIONS)('link.jitter_distribution', distribution)
    reorder = raw.get('reorder', False)
    if not isinstance(reorder, bool):
        raise _fail(path, f'link.reorder={reorder!r} must be true or false')
    burst = _number(path, 'link.burst_length', raw.get('burst_length', 4.0), lo=1.0)
    out = {
        'direction': _link_axis(
            path, raw, 'direction', 'both', _link_choice(path, LINK_DIRECTIONS)
        ),
        'delay_s': _link_axis(path, raw, 'delay_s', 0.0, lambda k, x: _number(path, k, x, lo=0.0)),
        'jitter_s': _link_axis(
            path, raw, 'jitter_s', 0.0, lambda k, x: _number(path, k, x, lo=0.0)
        ),
        # below 1: a link that loses every message carries no flight
        'loss': _link_axis(
            path, raw, 'loss', 0.0, lambda k, x: _number(path, k, x, lo=0.0, hi=0.99)
        ),
        'loss_model': _link_axis(
            path, raw, 'loss_model', 'bernoulli', _link_choice(path, LINK_LOSS_MODELS)
        ),
        'jitter_distribution': distribution,
        'burst_length': burst,
        'reorder': reorder,
    }
    if 'gilbert_elliott' in out['loss_model']:
        # loss = p / (p + r) with r = 1 / burst_length: p = loss r / (1 - loss) must be <= 1
        top = max(out['loss'])
        if top / (1.0 - top) / burst > 1.0:
            raise _fail(
                path,
                f'link.loss={top:g}: a Gilbert-Elliott link with mean bursts of {burst:g} '
                f'messages loses at most {burst / (1.0 + burst):g} of them',
            )
    bound = JITTER_BOUND[distribution]
    for jitter in out['jitter_s']:
        if not any(jitter * bound <= delay + 1e-15 for delay in out['delay_s']):
            raise _fail(
                path,
                f'link.jitter_s={jitter:g} needs a delay_s of at least {jitter * bound:g} s '
                f'({distribution} jitter: a delay is never negative); link.delay_s has none',
            )
    out['points'] = _link_points(out, bound)
    return out


def _link_points(link: dict, bound: float) -> list[tuple]:
    """The grid of link settings in axis order, without the (delay, jitter) pairs the link model
    refuses, the loss model 'none' where nothing is lost (and each point once)."""
    points = []
    for direction, delay, jitter, loss, model in itertools.product(*(link[k] for k in LINK_AXES)):
        if jitter * bound > delay + 1e-15:
            continue
        point = (direction, delay, jitter, loss, model if loss > 0 else 'none')
        if point not in points:
            points.append(point)
    return points


def link_direction_params(link: dict, point: tuple) -> dict:
    """The LinkParams fields of each direction of the link (``imu``, ``thrust_cmd``, the prefixes
    of quad_ftc_common.link.DIRECTIONS) for one point of the link grid; the direction the point
    does not impair gets the defaults (no delay, no loss)."""
    direction, delay, jitter, loss, model = point
    impaired = {
        'delay_s': float(delay),
        'jitter_s': float(jitter),
        'jitter_distribution': link['jitter_distribution'],
        'loss_model': model,
        'reorder': link['reorder'],
    }
    if model == 'bernoulli':
        impaired['loss_prob'] = float(loss)
    elif model == 'gilbert_elliott':
        # every message lost in the bad state and none in the good one: a burst is a stay in the
        # bad state, of mean length 1 / r; stationary loss p / (p + r) = loss
        r = 1.0 / link['burst_length']
        impaired.update(ge_p_good_bad=loss * r / (1.0 - loss), ge_p_bad_good=r)
    clean = dataclasses.asdict(LinkParams())
    full = {**clean, **impaired}
    LinkParams(**full).validate()
    return {
        'imu': full if direction in ('both', 'imu') else clean,
        'thrust_cmd': full if direction in ('both', 'command') else clean,
    }


def link_is_random(link_params: dict) -> bool:
    """True if the seed changes the link's flights: some direction has jitter or loss."""
    directions = [LinkParams(**p) for p in link_params.values()]
    return any(d.jitter_s > 0 or d.loss_rate() > 0 for d in directions)


def _load_sampling(path: Path, raw) -> dict:
    raw = {'mode': raw} if isinstance(raw, str) else (raw or {'mode': 'grid'})
    if not isinstance(raw, dict) or raw.get('mode') not in ('grid', 'random'):
        raise _fail(
            path, f'sampling: {{mode: grid}} or {{mode: random, cases: N, seed: S}}; got {raw!r}'
        )
    if raw['mode'] == 'grid':
        if set(raw) != {'mode'}:
            raise _fail(
                path, f'sampling: grid takes no other key (got {sorted(set(raw) - {"mode"})})'
            )
        return {'mode': 'grid'}
    if set(raw) != {'mode', 'cases', 'seed'}:
        raise _fail(path, 'sampling: random needs exactly cases and seed')
    return {
        'mode': 'random',
        'cases': _integer(path, 'sampling.cases', raw['cases'], 1, 10_000_000),
        'seed': _integer(path, 'sampling.seed', raw['seed'], 0, None),
    }


def _read_doc(path: Path) -> tuple[str, dict]:
    """The spec's text and its YAML document, checked for the top-level keys."""
    text = path.read_text()
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise _fail(path, f'invalid YAML{where}: {problem}') from None
    if not isinstance(doc, dict):
        raise _fail(path, 'expected a mapping at the top level')
    unknown = sorted(set(doc) - SPEC_KEYS)
    if unknown:
        raise _fail(path, f'unknown key(s) {unknown}; accepted: {sorted(SPEC_KEYS)}')
    missing = [k for k in REQUIRED_KEYS if k not in doc]
    if missing:
        raise _fail(path, f'missing key(s) {missing}')
    return text, doc


def _load_duration(path: Path, dur) -> tuple[float | None, float | None]:
    """(fixed duration [s] or None, after_last_fault [s] or None)."""
    if isinstance(dur, dict):
        if set(dur) != {'after_last_fault'}:
            raise _fail(path, f'duration: a number [s] or {{after_last_fault: s}}; got {dur!r}')
        return None, _number(
            path, 'duration.after_last_fault', dur['after_last_fault'], lo=0.0, lo_open=True
        )
    return _number(path, 'duration', dur, lo=0.0, lo_open=True), None


def _load_success(path: Path, raw, after: float | None) -> dict:
    """The success criterion: the defaults with the spec's values."""
    success = dict(SUCCESS_DEFAULTS)
    raw = raw or {}
    if not isinstance(raw, dict) or set(raw) - set(SUCCESS_DEFAULTS):
        raise _fail(path, f'success: accepted keys {sorted(SUCCESS_DEFAULTS)}')
    for k, v in raw.items():
        success[k] = _number(path, f'success.{k}', v, lo=0.0, lo_open=k != 'recovery_within_s')
    if after is not None and after < success['recovery_within_s']:
        raise _fail(
            path,
            f'duration.after_last_fault={after:g} s is shorter than '
            f'success.recovery_within_s={success["recovery_within_s"]:g} s: '
            f'recovery could not be judged',
        )
    return success


def _load_compare(path: Path, report, controllers: dict) -> list | None:
    """The pair of the difference map: ``report.compare``, else iifc and smc when both fly."""
    compare = (report or {}).get('compare')
    if report is not None and (not isinstance(report, dict) or set(report) - {'compare'}):
        raise _fail(path, 'report: accepted key compare')
    if compare is not None and (
        not isinstance(compare, list) or len(compare) != 2 or set(compare) - set(controllers)
    ):
        raise _fail(
            path, f'report.compare: two of the controllers {sorted(controllers)}; got {compare!r}'
        )
    if compare is None and {'iifc', 'smc'} <= set(controllers):
        compare = ['iifc', 'smc']
    return compare


def load_spec(name_or_path: str) -> SweepSpec:
    """Read and check a sweep spec; raises :class:`SweepSpecError` with one line naming what is
    wrong."""
    path = spec_path(name_or_path)
    text, doc = _read_doc(path)
    sampling = _load_sampling(path, doc.get('sampling'))
    random_mode = sampling['mode'] == 'random'
    base = _load_base(path, doc['base_scenario'])
    duration, after = _load_duration(path, doc['duration'])
    success = _load_success(path, doc.get('success'), after)
    metrics = doc.get('metrics', list(METRICS))
    if not isinstance(metrics, list) or not metrics or set(metrics) - set(METRICS):
        raise _fail(path, f'metrics: a non-empty list of {", ".join(METRICS)}; got {metrics!r}')
    seeds = [
        _integer(path, 'seeds', s, 0, 2**32 - 1) for s in grid_values(path, 'seeds', doc['seeds'])
    ]
    controllers = _load_controllers(path, doc['controllers'])
    compare = _load_compare(path, doc.get('report'), controllers)
    # loaded in this order, so that of several errors the same one is reported first
    profiles = _load_profiles(path, base, doc['plant_profiles'])
    fault = _load_fault(path, 'fault', doc['fault'], FAULT_AXES, random_mode)
    second_fault = (
        _load_fault(path, 'second_fault', doc['second_fault'], SECOND_FAULT_AXES, random_mode)
        if doc.get('second_fault') is not None
        else None
    )
    spec = SweepSpec(
        name=path.stem,
        path=path,
        text=text,
        description=str(doc.get('description', '')),
        base=base,
        duration=duration,
        after_last_fault_s=after,
        profiles=profiles,
        controllers=controllers,
        fault=fault,
        second_fault=second_fault,
        actuator_model=_load_model(path, doc.get('actuator_model')),
        link=_load_link(path, doc.get('link')),
        seeds=seeds,
        sampling=sampling,
        metrics=list(metrics),
        success=success,
        compare=compare,
    )
    spec.columns = axis_columns(spec)
    return spec


# ----- cases ------------------------------------------------------------------------------------
def axis_columns(spec: SweepSpec) -> list[str]:
    cols = [
        'profile',
        'controller',
        'fault_pattern',
        'fault_rotor',
        'fault_lambda',
        'fault_onset_s',
    ]
    if spec.second_fault is not None:
        cols += ['second_pattern', 'second_rotor', 'second_lambda', 'second_onset_s']
    if spec.actuator_model is not None:
        cols += ['model_time_constant_factor', 'model_shape', 'model_delay_offset_steps']
    if spec.link is not None:
        cols += list(LINK_COLUMNS)
    return cols + ['seed']


def fault_entry(fault: dict, pattern: str, rotor: int, lam, onset: float) -> dict:
    """One entry of a quad_ftc_fault schedule for this fault."""
    entry = {'rotor': int(rotor), 'pattern': pattern, 'start': float(onset)}
    if pattern in SEVERITY_PATTERNS:
        entry['lambda'] = float(lam)
    if pattern == 'loe_ramp':
        entry['end'] = float(onset) + fault['ramp_s']
    if pattern == 'intermittent':
        entry['period'] = fault['period_s']
        entry['duty'] = fault['duty']
    if pattern == 'hard_over':
        entry['level'] = fault['level']
    return entry


def is_seed_dependent(plant_params: dict) -> bool:
    """True if the seed changes this plant's flights: some noise is on (Plant.measure draws its
    normals every sample, but multiplies them by these and nothing else uses the generator)."""
    return any(float(plant_params.get(k, 0.0)) > 0.0 for k in NOISE_PARAMETERS)


def uses_actuator_model(controller_params: dict) -> bool:
    """True if the controller's output depends on its actuator model: the I&I observer runs (a
    registration presetting the law ``iifc``: iifc, iifc_control_law) and its regressor comes
    from the model."""
    if controller_params.get('observer_regressor') != 'actuator_model':
        return False
    registration = registry.resolve(controller_params.get('controller', 'iifc'))
    return registration.preset.get('controller') == 'iifc'


def actuator_model_overrides(
    plant_params: dict, factor: float, shape: str, delay_offset: int
) -> dict:
    """Controller parameters of an actuator model ``factor`` times the plant's motor lag (spin-down
    scaled from the plant's for ``up_down``, equal to the model's spin-up for ``symmetric``), with
    the plant's command delay plus ``delay_offset`` control periods."""
    up = float(plant_params['motor_time_constant'])
    down = float(plant_params['motor_time_constant_down'])
    down = up if down < 0 else down
    model_up = factor * up
    # -1: the parameter's own "spin-down = spin-up" (also the only valid value when the model has
    # no lag)
    model_down = factor * down if shape == 'up_down' and model_up > 0 else -1.0
    return {
        'observer_regressor': 'actuator_model',
        'actuator_time_constant': model_up,
        'actuator_time_constant_down': model_down,
        'actuator_delay_steps': int(plant_params['command_delay_steps']) + int(delay_offset),
    }


def _fault_values(fault: dict, timing: str) -> list[tuple]:
    """(pattern, rotor, lambda, timing) of a grid over one fault; lambda None where it does not
    apply."""
    out = []
    for pattern in fault['pattern']:
        lams = fault['lambda'] if pattern in SEVERITY_PATTERNS else [None]
        out += list(itertools.product([pattern], fault['rotor'], lams, fault[timing]))
    return out


def _draw_fault(rng: np.random.Generator, fault: dict, timing: str) -> tuple:
    pattern = fault['pattern'][rng.integers(len(fault['pattern']))]
    rotor = fault['rotor'][rng.integers(len(fault['rotor']))]
    lam = None
    if pattern in SEVERITY_PATTERNS:
        lams = fault['lambda']
        # drawn values rounded to 1e-4 so that a row's lambda is the one flown, printed in full
        lam = (
            round(float(rng.uniform(*lams['uniform'])), 4)
            if isinstance(lams, dict)
            else lams[rng.integers(len(lams))]
        )
    return pattern, rotor, lam, fault[timing][rng.integers(len(fault[timing]))]


def _axis_tuples(spec: SweepSpec) -> list[tuple]:
    """(profile, controller, first fault, second fault or None, model or None, link point or
    None, seed) per case, before the rules that drop what does not apply."""
    model_grid = (
        [None]
        if spec.actuator_model is None
        else list(itertools.product(*(spec.actuator_model[k] for k in MODEL_AXES)))
    )
    link_grid = [None] if spec.link is None else spec.link['points']
    if spec.sampling['mode'] == 'grid':
        firsts = _fault_values(spec.fault, 'onset_s')
        seconds = (
            [None] if spec.second_fault is None else _fault_values(spec.second_fault, 'after_s')
        )
        return list(
            itertools.product(
                spec.profiles, spec.controllers, firsts, seconds, model_grid, link_grid, spec.seeds
            )
        )
    rng = np.random.default_rng(spec.sampling['seed'])
    out = []
    for _ in range(spec.sampling['cases']):
        profile = list(spec.profiles)[rng.integers(len(spec.profiles))]
        ctl = list(spec.controllers)[rng.integers(len(spec.controllers))]
        first = _draw_fault(rng, spec.fault, 'onset_s')
        second = (
            None if spec.second_fault is None else _draw_fault(rng, spec.second_fault, 'after_s')
        )
        model = model_grid[rng.integers(len(model_grid))]
        # drawn only for a link spec, so the other specs keep their draws
        point = None if spec.link is None else link_grid[rng.integers(len(link_grid))]
        seed = spec.seeds[rng.integers(len(spec.seeds))]
        out.append((profile, ctl, first, second, model, point, seed))
    return out


def case_id(case: dict) -> str:
    """Hash of everything that determines the case's row (16 hex digits)."""
    body = {k: v for k, v in case.items() if k != 'case_id'}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def generate_cases(spec: SweepSpec) -> list[dict]:
    """The spec's cases, in a fixed order, each with its effective parameters and ``case_id``;
    duplicates (axes that do not apply, collapsed) appear once."""
    cases, seen = [], set()
    for profile, ctl_name, first, second, model, point, seed in _axis_tuples(spec):
        faults, axes = _faults_and_axes(spec, profile, ctl_name, first, second)
        link = None if point is None else link_direction_params(spec.link, point)
        duration = _case_duration(spec, faults)
        sc = copy.deepcopy(spec.profiles[profile])
        sc['duration'] = float(duration)
        sc['fault_schedule'] = {'faults': sorted(faults, key=lambda f: f['start'])}
        sc['nodes']['controller'] = {
            **(sc['nodes'].get('controller') or {}),
            **spec.controllers[ctl_name],
        }
        sc['seed'] = int(seed)
        law = spec.controllers[ctl_name]['controller']
        params = scenario.effective_parameters(sc, law, realtime=False, recording=False)
        seed_dependent = is_seed_dependent(params['plant']) or (
            link is not None and link_is_random(link)
        )
        if not seed_dependent:  # the same flight for every seed: fly it once
            sc['seed'] = axes_seed = int(spec.seeds[0])
            params = scenario.effective_parameters(sc, law, realtime=False, recording=False)
        else:
            axes_seed = int(seed)
        if spec.actuator_model is not None:
            params = _with_actuator_model(spec, sc, params, law, profile, model, axes)
        if point is not None:
            axes.update(zip(LINK_COLUMNS, point))
        axes['seed'] = axes_seed
        case = {
            'spec': spec.name,
            'axes': axes,
            'law': law,
            'seed_dependent': seed_dependent,
            'duration_s': float(duration),
            'fault_schedule': sc['fault_schedule'],
            'parameters': params,
            'success': dict(spec.success),
            'metrics': list(spec.metrics),
        }
        if link is not None:  # only then: a case without a link keeps its case_id
            case['link'] = link
        case['case_id'] = case_id(case)
        if case['case_id'] in seen:
            continue
        seen.add(case['case_id'])
        cases.append(case)
    return cases


def _faults_and_axes(spec: SweepSpec, profile: str, ctl_name: str, first, second):
    """A case's fault entries and the axes that name it (profile, controller, the faults)."""
    pattern, rotor, lam, onset = first
    faults = [fault_entry(spec.fault, pattern, rotor, lam, onset)]
    axes = {
        'profile': profile,
        'controller': ctl_name,
        'fault_pattern': pattern,
        'fault_rotor': rotor,
        'fault_lambda': lam,
        'fault_onset_s': onset,
    }
    if spec.second_fault is not None:
        p2, r2, l2, after = second
        faults.append(fault_entry(spec.second_fault, p2, r2, l2, onset + after))
        axes.update(
            {
                'second_pattern': p2,
                'second_rotor': r2,
                'second_lambda': l2,
                'second_onset_s': onset + after,
            }
        )
    return faults, axes


def _case_duration(spec: SweepSpec, faults: list[dict]) -> float:
    """The flight's length [s]: the spec's, or the last onset plus ``after_last_fault``; long
    enough for the success test's recovery window, or a SweepSpecError."""
    last_onset = max(f['start'] for f in faults)
    duration = spec.duration if spec.duration is not None else last_onset + spec.after_last_fault_s
    if duration < last_onset + spec.success['recovery_within_s'] - 1e-9:
        raise SweepSpecError(
            f'{spec.path}: duration {duration:g} s ends less than '
            f'success.recovery_within_s after the fault at {last_onset:g} s'
        )
    return duration


def _with_actuator_model(spec, sc: dict, params: dict, law: str, profile: str, model, axes: dict):
    """The effective parameters with the case's actuator-model error applied to a controller that
    uses an actuator model (its axes recorded); the others unchanged (their model axes None)."""
    keys = ('model_time_constant_factor', 'model_shape', 'model_delay_offset_steps')
    if not uses_actuator_model(params['controller']):
        axes.update(dict.fromkeys(keys))
        return params
    factor, shape, offset = model
    over = actuator_model_overrides(params['plant'], factor, shape, offset)
    if over['actuator_delay_steps'] < 0:
        plant_delay = params['plant']['command_delay_steps']
        raise SweepSpecError(
            f'{spec.path}: actuator_model.delay_offset_steps='
            f'{offset} gives a model delay of '
            f'{over["actuator_delay_steps"]} steps on profile '
            f'{profile} (plant command_delay_steps {plant_delay})'
        )
    sc['nodes']['controller'].update(over)
    axes.update(dict(zip(keys, (factor, shape, offset))))
    return scenario.effective_parameters(sc, law, realtime=False, recording=False)


def ros_scenario(case: dict, spec_name: str = 'sweep', spec_path: str = '') -> dict:
    """A scenario dict for ``launcher.run_one`` that gives the nodes this case's effective
    parameters: every parameter as a node override, no profile files (so a worker reads no file of
    the checkout)."""
    text = json.dumps(
        {k: case[k] for k in ('axes', 'duration_s', 'fault_schedule')}, sort_keys=True
    )
    return {
        'name': f'sweep-{spec_name}',
        'path': spec_path,
        'text': text,
        'variant': case['case_id'],
        'description': f'sweep case {case["case_id"]}',
        'duration': case['duration_s'],
        'seed': int(case['parameters']['plant']['seed']),
        'controllers': [case['law']],
        'record': True,
        'startup_timeout': float(case['parameters']['plant'].get('startup_timeout_s', 60.0)),
        'fault_schedule': copy.deepcopy(case['fault_schedule']),
        'params_files': {},
        'nodes': copy.deepcopy(case['parameters']),
    }

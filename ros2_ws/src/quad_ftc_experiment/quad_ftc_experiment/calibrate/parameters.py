"""The plant parameters ``calibrate --bag`` can fit: their names, units, default start values and
bounds, and the method that estimates each (docs/calibration.md).

Three methods:

* ``shooting``: the prediction error over short horizons (multiple shooting, see
  :mod:`quad_ftc_experiment.calibrate.shooting`), minimised by CMA-ES;
* ``profile``: an integer searched exactly, each value with its own CMA-ES run of the shooting
  parameters (the profile of the cost over the integers), the best value kept;
* ``statistics``: a noise or bias parameter from the statistics of the residuals (the gyro against
  the truth or against the fitted one-step prediction, the attitude against the truth or against
  the gyro's rotation); shooting would not see them (a constant gyro bias cancels in a prediction
  started from the measured rate, white noise is not a prediction error of the model).

A vector parameter of the plant is fitted per component: ``thrust_scale[2]`` is rotor 2's (1-based:
the paper's rotor numbering), ``disturbance_torque[1]`` the body x axis; the bare name
(``thrust_scale``) means all its components.
"""

from __future__ import annotations

from dataclasses import dataclass
import re

SHOOTING, PROFILE, STATISTICS = 'shooting', 'profile', 'statistics'


class CalibrationError(ValueError):
    """Bad input to the calibration (a one-line message; the command exits with 2)."""


@dataclass(frozen=True)
class Quantity:
    """One fittable plant parameter (all of its components share unit, start and bounds)."""

    name: str  # the --fit name
    plant_key: str  # the PlantParams field it sets
    size: int  # components (1: a scalar)
    method: str
    unit: str
    start: float  # default start value of each component
    lower: float
    upper: float
    relative: bool = False  # a factor on the bag's value (inertia_scale) rather than a value
    what: str = ''


CATALOGUE = (
    Quantity(
        'motor_time_constant', 'motor_time_constant', 1, SHOOTING, 's', 0.02, 0.0, 0.2,
        what='first-order rotor lag, spin-up',
    ),
    Quantity(
        'motor_time_constant_down', 'motor_time_constant_down', 1, SHOOTING, 's', 0.02, 0.0, 0.2,
        what='rotor lag, spin-down',
    ),
    Quantity(
        'command_delay_steps', 'command_delay_steps', 1, PROFILE, 'control steps', 0, 0, 5,
        what='transport delay between the command and the rotors',
    ),
    Quantity(
        'thrust_scale', 'thrust_scale', 4, SHOOTING, '1', 1.0, 0.5, 1.5,
        what="rotor's thrust coefficient against the nominal (an LOE from the start shows here)",
    ),
    Quantity(
        'inertia_scale', 'inertia', 3, SHOOTING, '1', 1.0, 0.5, 2.0, relative=True,
        what="moment of inertia against the bag's J_i",
    ),
    Quantity(
        'disturbance_torque', 'disturbance_torque', 3, SHOOTING, 'N m', 0.0, -0.1, 0.1,
        what='constant body torque (e.g. a centre-of-gravity offset)',
    ),
    Quantity(
        'gyro_noise_density', 'gyro_noise_density', 1, STATISTICS, 'rad/s/sqrt(Hz)', 0.0, 0.0,
        0.01, what='white gyro noise',
    ),
    Quantity(
        'gyro_bias', 'gyro_bias', 3, STATISTICS, 'rad/s', 0.0, -0.1, 0.1,
        what='constant gyro bias',
    ),
    Quantity(
        'attitude_noise_std', 'attitude_noise_std', 1, STATISTICS, 'rad', 0.0, 0.0, 0.05,
        what='attitude-estimate noise per axis',
    ),
)  # fmt: skip
BY_NAME = {q.name: q for q in CATALOGUE}


@dataclass(frozen=True)
class Component:
    """One fitted number: ``quantity`` (component ``index``, 0-based), its start and bounds."""

    quantity: Quantity
    index: int
    start: float
    lower: float
    upper: float

    @property
    def label(self) -> str:
        q = self.quantity
        return q.name if q.size == 1 else f'{q.name}[{self.index + 1}]'

    @property
    def method(self) -> str:
        return self.quantity.method


_COMPONENT = re.compile(r'^(\w+?)(?:\[(\d+)\])?$')


def _expand(name: str) -> list[tuple[Quantity, int]]:
    m = _COMPONENT.match(name.strip())
    quantity = BY_NAME.get(m.group(1)) if m else None
    if quantity is None:
        known = ', '.join(q.name for q in CATALOGUE)
        raise CalibrationError(f'unknown parameter {name.strip()!r} to fit (known: {known})')
    if m.group(2) is None:
        return [(quantity, i) for i in range(quantity.size)]
    index = int(m.group(2)) - 1
    if quantity.size == 1 or not 0 <= index < quantity.size:
        raise CalibrationError(
            f'{name.strip()!r}: {quantity.name} has '
            + ('no components' if quantity.size == 1 else f'components 1..{quantity.size}')
        )
    return [(quantity, index)]


def _assignments(text: str | None, what: str) -> dict[str, str]:
    """``a=1,b[2]=3`` -> {'a': '1', 'b[2]': '3'}."""
    out = {}
    for item in filter(None, (x.strip() for x in (text or '').split(','))):
        if '=' not in item:
            raise CalibrationError(f'--{what}: {item!r} is not NAME=VALUE')
        key, value = item.split('=', 1)
        out[key.strip()] = value.strip()
    return out


def _number(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise CalibrationError(f'{what}: {text!r} is not a number') from None


def _overrides(text: str | None, option: str, parse) -> dict[tuple[str, int], object]:
    """--start / --bounds values by (quantity name, component)."""
    out = {}
    for key, value in _assignments(text, option).items():
        for quantity, index in _expand(key):
            out[(quantity.name, index)] = parse(value, f'--{option} {key}')
    return out


def _bounds(text: str, what: str) -> tuple[float, float]:
    if ':' not in text:
        raise CalibrationError(f'{what}: {text!r} is not LOWER:UPPER')
    lo, hi = (_number(x, what) for x in text.split(':', 1))
    if not lo < hi:
        raise CalibrationError(f'{what}: lower bound {lo:g} is not below upper bound {hi:g}')
    return lo, hi


def parse_fit(fit: str, start: str | None = None, bounds: str | None = None) -> list[Component]:
    """The components to fit from ``--fit a,b,c``, ``--start NAME=V,...`` and ``--bounds
    NAME=LO:HI,...``; CalibrationError on an unknown name, or a start outside its bounds."""
    chosen: list[tuple[Quantity, int]] = []
    for name in filter(None, (x.strip() for x in fit.split(','))):
        chosen += [c for c in _expand(name) if c not in chosen]
    if not chosen:
        raise CalibrationError('--fit names no parameter')
    starts = _overrides(start, 'start', _number)
    limits = _overrides(bounds, 'bounds', _bounds)
    for key in (*starts, *limits):
        if key not in [(q.name, i) for q, i in chosen]:
            raise CalibrationError(f'--start/--bounds for {key[0]}, which --fit does not name')
    out = []
    for quantity, index in chosen:
        lo, hi = limits.get((quantity.name, index), (quantity.lower, quantity.upper))
        x0 = starts.get((quantity.name, index), quantity.start)
        comp = Component(quantity, index, float(x0), float(lo), float(hi))
        if quantity.method == PROFILE and not (lo == int(lo) and hi == int(hi) and x0 == int(x0)):
            raise CalibrationError(f'{comp.label}: start and bounds must be integers')
        if not lo <= x0 <= hi:
            raise CalibrationError(
                f'{comp.label}: start value {x0:g} is outside its bounds [{lo:g}, {hi:g}]'
            )
        out.append(comp)
    return out


def plant_values(components: list[Component], values: list[float], base: dict) -> dict:
    """The plant parameters ``components`` = ``values`` set, on top of ``base`` (the bag's plant
    parameters): vectors filled per component, relative quantities multiplied into the bag's."""
    out: dict = {}
    for comp, value in zip(components, values):
        q = comp.quantity
        if q.method == PROFILE:
            value = int(round(value))
        if q.size == 1:
            out[q.plant_key] = float(value) if q.method != PROFILE else value
            continue
        vec = list(out.get(q.plant_key, base.get(q.plant_key, [1.0] * q.size)))
        factor = float(base[q.plant_key][comp.index]) if q.relative else 1.0
        vec[comp.index] = float(value) * factor
        out[q.plant_key] = vec
    return out

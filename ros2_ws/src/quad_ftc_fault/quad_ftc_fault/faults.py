"""Actuator fault models and schedules (pure Python, no rclpy).

The fault patterns are those listed in Section 2.2 of the paper, applied to the *actual* thrust a
rotor produces (after its motor lag and thrust limits):

- ``none``: healthy, f' = f.
- ``loe``: loss of effectiveness, f' = lambda * f with 0 < lambda <= 1 (eq. 4; the paper's list
  writes lambda_i(t) f_i(t_f), which contradicts eq. (4); we follow eq. (4), the model the observer
  estimates).
- ``loe_ramp``: lambda goes linearly from 1 at ``start`` to ``lambda`` at ``end`` and stays there.
- ``intermittent``: lambda during the on-phase of a square wave (``period`` s, ``duty`` in (0, 1])
  between ``start`` and ``end`` (``end`` omitted = forever); healthy in the off-phase and after
  ``end``.
- ``stuck`` (lock in place): f' = f(t_f), the actual thrust at the first evaluation at or after
  ``start``.
- ``float``: f' = 0.
- ``hard_over``: f' = f_max (``level: max``, default) or f_min (``level: min``).

A schedule is a list of entries ``{rotor: 1..4, pattern: ..., start: s, ...}``; an entry holds on
its rotor from ``start`` until the next entry for the same rotor. Entries must be in ascending
``start`` order. Unknown keys are rejected, so a typo never silently means "healthy".
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from typing import Any, Iterable, Mapping

import numpy as np

from quad_ftc_common.params import ParamsBase, require

N_ROTORS = 4
PATTERNS = ('none', 'loe', 'loe_ramp', 'intermittent', 'stuck', 'float', 'hard_over')

_ALLOWED_KEYS = {
    'none': {'rotor', 'pattern', 'start'},
    'loe': {'rotor', 'pattern', 'start', 'lambda'},
    'loe_ramp': {'rotor', 'pattern', 'start', 'end', 'lambda'},
    'intermittent': {'rotor', 'pattern', 'start', 'end', 'lambda', 'period', 'duty'},
    'stuck': {'rotor', 'pattern', 'start'},
    'float': {'rotor', 'pattern', 'start'},
    'hard_over': {'rotor', 'pattern', 'start', 'level'},
}
_REQUIRED_KEYS = {
    'none': {'rotor', 'pattern', 'start'},
    'loe': {'rotor', 'pattern', 'start', 'lambda'},
    'loe_ramp': {'rotor', 'pattern', 'start', 'end', 'lambda'},
    'intermittent': {'rotor', 'pattern', 'start', 'lambda', 'period'},
    'stuck': {'rotor', 'pattern', 'start'},
    'float': {'rotor', 'pattern', 'start'},
    'hard_over': {'rotor', 'pattern', 'start'},
}


@dataclass(frozen=True)
class InjectorSettings(ParamsBase):
    """Parameters of the injector node."""

    WHAT = 'injector'

    schedule_file: str = ''  # path of a schedule YAML; '' = the installed eq. (63) default
    schedule_yaml: str = ''  # inline schedule YAML text; wins when non-empty
    publish_rate: float = 50.0  # fault/lambda and fault/state rate [Hz] on the node clock
    publish_at_start: bool = False  # on sim time, publish at t = 0 too (else first at one
    #   period, as an rcl timer): the launcher sets it for an oracle whose samples wait for the
    #   fault/lambda of their stamp (quad_ftc_control.supervisor.TrueLambdaFeed), t = 0 included

    def validate(self) -> None:
        require(
            self.publish_rate > 0,
            'injector',
            'publish_rate',
            self.publish_rate,
            'a number > 0 [Hz]',
        )


# the patterns whose lambda_at(t) changes while they are in force
TIME_VARYING_PATTERNS = ('loe_ramp', 'intermittent')


class SimTimeTicker:
    """When a periodic task on sim time is due, from the clock's ticks: at the first tick at or
    after each multiple of ``period_ns`` (a tick that skips several periods fires once), as an rcl
    timer on ROS time does (from the first period on; from 0 with ``at_start``); a clock that goes
    back by more than a period starts the count again."""

    def __init__(self, period_ns: int, at_start: bool = False):
        self.period_ns = int(period_ns)
        self.next_ns = 0 if at_start else self.period_ns  # at_start: the multiple 0 counts too

    def due(self, now_ns: int) -> bool:
        if now_ns < self.next_ns - 2 * self.period_ns:  # the clock went back (a new run)
            self.next_ns = (now_ns // self.period_ns + 1) * self.period_ns
        if now_ns < self.next_ns:
            return False
        self.next_ns += self.period_ns * ((now_ns - self.next_ns) // self.period_ns + 1)
        return True


class FaultScheduleError(ValueError):
    """A fault schedule entry is invalid; the message names the entry and what is accepted."""


@dataclass(frozen=True)
class FaultEntry:
    """One scheduled fault on one rotor.

    Attributes
    ----------
    rotor : int
        Rotor number, 1..4 (paper's numbering, eq. 3).
    pattern : str
        One of :data:`PATTERNS`.
    start : float
        Time the entry takes effect [s].
    lam : float
        Effectiveness lambda in (0, 1] for ``loe``, ``loe_ramp`` (final value), ``intermittent``.
    end : float or None
        Ramp end (``loe_ramp``) or end of the intermittent window [s].
    period, duty : float
        Intermittent square wave period [s] and on-fraction.
    level : str
        ``max`` or ``min`` for ``hard_over``.
    """

    rotor: int
    pattern: str
    start: float
    lam: float = 1.0
    end: float | None = None
    period: float = 0.0
    duty: float = 0.5
    level: str = 'max'

    def lambda_at(self, t: float) -> float:
        """LOE multiplier of this entry at time t >= start (1 for non-LOE patterns)."""
        if self.pattern == 'loe':
            return self.lam
        if self.pattern == 'loe_ramp':
            frac = min(max((t - self.start) / (self.end - self.start), 0.0), 1.0)
            return 1.0 + (self.lam - 1.0) * frac
        if self.pattern == 'intermittent':
            if self.end is not None and t >= self.end:
                return 1.0
            phase = math.fmod(t - self.start, self.period)
            return self.lam if phase < self.duty * self.period else 1.0
        return 1.0

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {'rotor': self.rotor, 'pattern': self.pattern, 'start': self.start}
        if self.pattern in ('loe', 'loe_ramp', 'intermittent'):
            d['lambda'] = self.lam
        if self.pattern in ('loe_ramp', 'intermittent') and self.end is not None:
            d['end'] = self.end
        if self.pattern == 'intermittent':
            d['period'] = self.period
            d['duty'] = self.duty
        if self.pattern == 'hard_over':
            d['level'] = self.level
        return d


def _number(entry_name: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FaultScheduleError(f'{entry_name}: {key}={value!r} is not a number')
    x = float(value)
    if not math.isfinite(x):
        raise FaultScheduleError(f'{entry_name}: {key}={value!r} must be finite')
    return x


def _parse_entry(index: int, raw: Any) -> FaultEntry:
    name = f'fault entry {index + 1}'
    if not isinstance(raw, Mapping):
        raise FaultScheduleError(
            f'{name}: expected a mapping like {{rotor: 3, pattern: loe, '
            f'start: 80.0, lambda: 0.9}}, got {raw!r}'
        )
    pattern = raw.get('pattern')
    if pattern not in PATTERNS:
        raise FaultScheduleError(
            f'{name}: pattern={pattern!r} is unknown; accepted: {", ".join(PATTERNS)}'
        )
    name = f'fault entry {index + 1} ({pattern})'
    unknown = set(raw) - _ALLOWED_KEYS[pattern]
    if unknown:
        raise FaultScheduleError(
            f'{name}: unknown key(s) {sorted(unknown)}; accepted for '
            f'{pattern}: {sorted(_ALLOWED_KEYS[pattern])}'
        )
    missing = _REQUIRED_KEYS[pattern] - set(raw)
    if missing:
        raise FaultScheduleError(f'{name}: missing key(s) {sorted(missing)}')
    rotor = raw['rotor']
    if isinstance(rotor, bool) or not isinstance(rotor, int) or not 1 <= rotor <= N_ROTORS:
        raise FaultScheduleError(f'{name}: rotor={rotor!r} must be an integer 1..{N_ROTORS}')
    start = _number(name, 'start', raw['start'])
    if start < 0.0:
        raise FaultScheduleError(f'{name}: start={start} must be >= 0 s')
    kwargs: dict[str, Any] = {}
    if 'lambda' in raw:
        lam = _number(name, 'lambda', raw['lambda'])
        if not 0.0 < lam <= 1.0:
            raise FaultScheduleError(f'{name}: lambda={lam} must be in (0, 1]')
        kwargs['lam'] = lam
    if 'end' in raw:
        end = _number(name, 'end', raw['end'])
        if end <= start:
            raise FaultScheduleError(f'{name}: end={end} must be after start={start}')
        kwargs['end'] = end
    if pattern == 'intermittent':
        period = _number(name, 'period', raw['period'])
        if period <= 0.0:
            raise FaultScheduleError(f'{name}: period={period} must be > 0 s')
        kwargs['period'] = period
        duty = _number(name, 'duty', raw.get('duty', 0.5))
        if not 0.0 < duty <= 1.0:
            raise FaultScheduleError(f'{name}: duty={duty} must be in (0, 1]')
        kwargs['duty'] = duty
    if pattern == 'hard_over':
        level = raw.get('level', 'max')
        if level not in ('max', 'min'):
            raise FaultScheduleError(f"{name}: level={level!r} must be 'max' or 'min'")
        kwargs['level'] = level
    return FaultEntry(rotor=rotor, pattern=pattern, start=start, **kwargs)


class FaultSchedule:
    """Validated, immutable list of fault entries; evaluates the truth at any time."""

    def __init__(self, entries: Iterable[FaultEntry] = ()):
        self.entries: tuple[FaultEntry, ...] = tuple(entries)
        self._by_rotor: list[list[FaultEntry]] = [[] for _ in range(N_ROTORS)]
        for e in self.entries:
            self._by_rotor[e.rotor - 1].append(e)

    # ----- construction -------------------------------------------------------------------------
    @classmethod
    def from_entries(cls, raw_entries: Any) -> 'FaultSchedule':
        if raw_entries is None:
            raw_entries = []
        if not isinstance(raw_entries, (list, tuple)):
            raise FaultScheduleError(
                f'fault schedule: expected a list of entries, got {type(raw_entries).__name__}'
            )
        entries = [_parse_entry(i, raw) for i, raw in enumerate(raw_entries)]
        for i in range(1, len(entries)):
            if entries[i].start < entries[i - 1].start:
                raise FaultScheduleError(
                    f'fault entry {i + 1} ({entries[i].pattern}): start={entries[i].start} is '
                    f'before the previous entry start={entries[i - 1].start}; entries must be in '
                    f'ascending start order'
                )
        return cls(entries)

    @classmethod
    def from_mapping(cls, doc: Any) -> 'FaultSchedule':
        """From a parsed YAML document ``{faults: [...]}`` (or a bare list)."""
        if isinstance(doc, Mapping):
            unknown = set(doc) - {'faults'}
            if unknown:
                raise FaultScheduleError(
                    f'fault schedule: unknown top-level key(s) '
                    f"{sorted(unknown)}; accepted: 'faults'"
                )
            return cls.from_entries(doc.get('faults', []))
        return cls.from_entries(doc)

    @classmethod
    def from_yaml_text(cls, text: str) -> 'FaultSchedule':
        import yaml

        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise FaultScheduleError(
                f'fault schedule: invalid YAML: {str(exc).splitlines()[0]}'
            ) from None
        return cls.from_mapping(doc)

    @classmethod
    def from_file(cls, path: str) -> 'FaultSchedule':
        try:
            with open(path, encoding='utf-8') as fh:
                text = fh.read()
        except OSError as exc:
            raise FaultScheduleError(
                f'fault schedule: cannot read {path}: {exc.strerror}'
            ) from None
        return cls.from_yaml_text(text)

    @classmethod
    def from_json(cls, text: str) -> 'FaultSchedule':
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FaultScheduleError(f'fault schedule: invalid JSON: {exc}') from None
        return cls.from_mapping(doc)

    def to_json(self) -> str:
        return json.dumps({'faults': [e.to_dict() for e in self.entries]}, sort_keys=True)

    # ----- evaluation ---------------------------------------------------------------------------
    def active_entry(self, rotor_index: int, t: float) -> FaultEntry | None:
        """The entry in force on rotor ``rotor_index`` (0-based) at time t [s], or None."""
        active = None
        for e in self._by_rotor[rotor_index]:
            if e.start <= t:
                active = e
            else:
                break
        return active

    def lambda_truth(self, t: float) -> np.ndarray:
        """True LOE effectiveness per rotor at time t (1 where no LOE-type fault is in force),
        shape (4,)."""
        lam = np.ones(N_ROTORS)
        for i in range(N_ROTORS):
            e = self.active_entry(i, t)
            if e is not None:
                lam[i] = e.lambda_at(t)
        return lam

    def constant_span(self, t: float) -> tuple[float, float] | None:
        """[t_lo, t_hi) around t [s] over which :meth:`lambda_truth` and :meth:`describe` give
        what they give at t: no entry starts inside, and none in force at t varies with time
        (``loe_ramp``, ``intermittent``); None when one does."""
        for i in range(N_ROTORS):
            e = self.active_entry(i, t)
            if e is not None and e.pattern in TIME_VARYING_PATTERNS:
                return None
        lo, hi = -math.inf, math.inf
        for e in self.entries:
            if e.start <= t:
                lo = max(lo, e.start)
            else:
                hi = min(hi, e.start)
        return lo, hi

    def transition_times(self) -> list[float]:
        """Sorted distinct entry start times [s] (the paper's fault times)."""
        return sorted({e.start for e in self.entries})

    def describe(self, t: float) -> list[dict[str, Any]]:
        """Per rotor the entry in force at t, as plain dicts (pattern 'none' when healthy)."""
        out = []
        for i in range(N_ROTORS):
            e = self.active_entry(i, t)
            d = {'rotor': i + 1, 'pattern': 'none', 'start': 0.0} if e is None else e.to_dict()
            d['lambda_now'] = float(e.lambda_at(t)) if e is not None else 1.0
            out.append(d)
        return out


class FaultApplier:
    """Applies a schedule to actual rotor thrusts inside the plant.

    Over one integration sub-step the fault is an affine map of the rotor's (lagged, limited)
    thrust, f' = gain * f + offset, evaluated at the sub-step start; this keeps the plant's RK4
    exact for every pattern. The stuck pattern remembers f(t_f) per rotor.
    """

    def __init__(self, schedule: FaultSchedule | None, thrust_min: float, thrust_max: float):
        self.schedule = schedule if schedule is not None else FaultSchedule()
        self.thrust_min = float(thrust_min)
        self.thrust_max = float(thrust_max)
        self._stuck_value: dict[tuple[int, float], float] = {}
        # (schedule, t_lo, t_hi, gain, offset): the map last evaluated, valid for every t in
        # [t_lo, t_hi) (no entry starts inside, and no active pattern depends on t)
        self._constant_map: tuple | None = None

    def affine(self, t: float, thrust_actual) -> tuple[list[float], list[float]]:
        """Gain and offset per rotor (lists of 4) for the sub-step starting at t [s].

        Plain lists: this runs at the plant rate, where numpy's per-call overhead dominates.
        Between two entry start times a map with no ``loe_ramp`` or ``intermittent`` entry in force
        is constant, so it is reused.
        """
        cached = self._constant_map
        if cached is not None and cached[0] is self.schedule and cached[1] <= t < cached[2]:
            return list(cached[3]), list(cached[4])
        gain = [1.0, 1.0, 1.0, 1.0]
        offset = [0.0, 0.0, 0.0, 0.0]
        if not self.schedule.entries:
            return gain, offset
        constant = True
        for i in range(N_ROTORS):
            e = self.schedule.active_entry(i, t)
            if e is None or e.pattern == 'none':
                continue
            if e.pattern in ('loe', 'loe_ramp', 'intermittent'):
                gain[i] = e.lambda_at(t)
                if e.pattern != 'loe':
                    constant = False
            elif e.pattern == 'stuck':
                key = (i, e.start)
                if key not in self._stuck_value:
                    self._stuck_value[key] = float(thrust_actual[i])
                gain[i] = 0.0
                offset[i] = self._stuck_value[key]
            elif e.pattern == 'float':
                gain[i] = 0.0
            elif e.pattern == 'hard_over':
                gain[i] = 0.0
                offset[i] = self.thrust_max if e.level == 'max' else self.thrust_min
        if constant and t == t:
            # the entries in force change only at a start time: valid from the last start <= t to
            # the first start > t
            t_lo, t_hi = -math.inf, math.inf
            for e in self.schedule.entries:
                if e.start <= t:
                    if e.start > t_lo:
                        t_lo = e.start
                elif e.start < t_hi:
                    t_hi = e.start
            self._constant_map = (self.schedule, t_lo, t_hi, tuple(gain), tuple(offset))
        return gain, offset

    def apply(self, t: float, thrust_actual: np.ndarray) -> np.ndarray:
        """Thrust after the fault, f' = gain * f + offset, shape (4,) [N]."""
        gain, offset = self.affine(t, thrust_actual)
        return np.asarray(gain) * np.asarray(thrust_actual, dtype=float) + np.asarray(offset)

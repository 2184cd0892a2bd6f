"""A link impairment model, one direction of a link: delay, jitter, loss and reordering (pure,
seeded, deterministic; no ROS).

The link node of quad_ftc_experiment relays ``imu`` and ``rotors/thrust_cmd`` through one
:class:`LinkDirection` each, and a headless loop can put the same model between plant and
controller in sim time. ``transmit(t_send_s)`` gives the arrival time of a message sent at
``t_send_s``, or None when the link loses it; the times are in whatever clock the caller uses (the
link node: its steady wall clock; a headless loop: sim time).

The model, per message n sent at s_n:

* **Delay** d_n = ``delay_s`` + J_n, J_n independent, zero mean, standard deviation
  ``jitter_s``, bounded: ``uniform`` J ~ U[-sqrt(3) sigma, sqrt(3) sigma] (the default: the
  simplest law with a stated maximum) or ``normal``, a normal truncated at 3 of its own standard
  deviations and rescaled so that its standard deviation is ``jitter_s`` exactly (a bell shape
  without the unbounded tail that would give negative delays or arbitrary outliers). A params check
  keeps ``delay_s`` >= the largest |J|, so a delay is never negative and the mean delay is
  ``delay_s`` exactly.
* **Loss**: ``none``; ``bernoulli``, each message lost independently with ``loss_prob``; or
  ``gilbert_elliott``, a two-state Markov chain stepped once per message (good -> bad with
  ``ge_p_good_bad``, bad -> good with ``ge_p_bad_good``), the message lost with ``ge_loss_good`` in
  the good state and ``ge_loss_bad`` in the bad one. The chain starts good; message n is judged in
  the state the chain is in when it is sent, then the chain steps. Stationary P(bad) = p / (p + r)
  (p = ``ge_p_good_bad``, r = ``ge_p_bad_good``), loss rate P(good) h_good + P(bad) h_bad; with
  h_bad = 1 and h_good = 0, a burst of losses is a stay in the bad state, of geometric length
  P(L = k) = (1 - r)^(k - 1) r, mean 1 / r.
* **Order**: with ``reorder`` false (the default) the link is FIFO: a message whose drawn arrival
  is before the previous message's arrival is held until then (a = max(s_n + d_n, a_prev), as a
  single queue or a serial line delivers), so order is kept and the delay of a held message is
  longer than drawn. With ``reorder`` true the delays are independent and a later message may
  overtake an earlier one (as datagrams on different paths do); the delay statistics are then
  exactly the configured ones. With the jitter's full range 2 sqrt(3) ``jitter_s`` (uniform) below
  the send period nothing is ever held or overtaken, and the two agree.

The loss and delay draws come from two streams spawned from the seed, so the same seed loses the
same messages whatever the delay settings (common random numbers across a sweep's delay axis).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import re

import numpy as np

from quad_ftc_common.params import ParamsBase, require, require_control_qos

JITTER_DISTRIBUTIONS = ('uniform', 'normal')
LOSS_MODELS = ('none', 'bernoulli', 'gilbert_elliott')
NORMAL_TRUNCATION = 3.0  # the normal jitter is truncated at this many of its standard deviations


def _truncated_normal_std(bound: float) -> float:
    """Standard deviation of a standard normal truncated to [-bound, bound] (symmetric, so
    Var = 1 - 2 b phi(b) / (2 Phi(b) - 1))."""
    phi = math.exp(-0.5 * bound * bound) / math.sqrt(2.0 * math.pi)
    mass = math.erf(bound / math.sqrt(2.0))  # 2 Phi(b) - 1
    return math.sqrt(1.0 - 2.0 * bound * phi / mass)


NORMAL_STD_TRUNCATED = _truncated_normal_std(NORMAL_TRUNCATION)
# largest |J| / jitter_s of each distribution (uniform: sqrt(3); normal: 3 / its truncated std)
JITTER_BOUND = {
    'uniform': math.sqrt(3.0),
    'normal': NORMAL_TRUNCATION / NORMAL_STD_TRUNCATED,
}


@dataclass(frozen=True)
class LinkParams(ParamsBase):
    """Impairment of one direction of a link (times in the caller's clock, seconds)."""

    WHAT = 'link'

    delay_s: float = 0.0  # fixed (mean) delay [s]
    jitter_s: float = 0.0  # standard deviation of the delay around delay_s [s]
    jitter_distribution: str = 'uniform'  # 'uniform' | 'normal' (truncated at 3 sigma),
    #                                      both bounded, delay_s >= their largest deviation
    loss_model: str = 'none'  # 'none' | 'bernoulli' | 'gilbert_elliott'
    loss_prob: float = 0.0  # bernoulli: probability that a message is lost
    ge_p_good_bad: float = 0.0  # gilbert_elliott: P(good -> bad) per message
    ge_p_bad_good: float = 1.0  # gilbert_elliott: P(bad -> good) per message (mean burst 1/p)
    ge_loss_good: float = 0.0  # gilbert_elliott: loss probability in the good state
    ge_loss_bad: float = 1.0  # gilbert_elliott: loss probability in the bad state
    reorder: bool = False  # let a later message overtake (independent delays); false = FIFO

    def validate(self) -> None:
        w = self.WHAT
        require(self.delay_s >= 0, w, 'delay_s', self.delay_s, 'a number >= 0 [s]')
        require(self.jitter_s >= 0, w, 'jitter_s', self.jitter_s, 'a number >= 0 [s]')
        require(
            self.jitter_distribution in JITTER_DISTRIBUTIONS,
            w,
            'jitter_distribution',
            self.jitter_distribution,
            ' or '.join(repr(d) for d in JITTER_DISTRIBUTIONS),
        )
        bound = JITTER_BOUND[self.jitter_distribution]
        require(
            self.jitter_s * bound <= self.delay_s + 1e-15,
            w,
            'jitter_s',
            self.jitter_s,
            f'at most delay_s / {bound:.4g} = {self.delay_s / bound:.6g} s for '
            f'{self.jitter_distribution} jitter (a delay is never negative)',
        )
        require(
            self.loss_model in LOSS_MODELS,
            w,
            'loss_model',
            self.loss_model,
            ' or '.join(repr(m) for m in LOSS_MODELS),
        )
        for name in ('loss_prob', 'ge_p_good_bad', 'ge_p_bad_good', 'ge_loss_good', 'ge_loss_bad'):
            value = getattr(self, name)
            require(0.0 <= value <= 1.0, w, name, value, 'a probability in [0, 1]')

    @property
    def impaired(self) -> bool:
        """Whether this direction changes anything (a delay, jitter or possible loss)."""
        return self.delay_s > 0 or self.jitter_s > 0 or self.loss_rate() > 0

    def loss_rate(self) -> float:
        """The long-run fraction of messages lost (stationary, for Gilbert-Elliott)."""
        if self.loss_model == 'bernoulli':
            return self.loss_prob
        if self.loss_model == 'gilbert_elliott':
            p, r = self.ge_p_good_bad, self.ge_p_bad_good
            if p + r == 0.0:  # the chain never leaves the good state it starts in
                return self.ge_loss_good
            bad = p / (p + r)
            return (1.0 - bad) * self.ge_loss_good + bad * self.ge_loss_bad
        return 0.0


COUNTERS = ('sent', 'delivered', 'lost', 'bursts', 'longest_burst', 'held', 'overtaken')


class LinkDirection:
    """One direction of a link under :class:`LinkParams`, from ``seed`` (an int or a
    numpy SeedSequence). ``counters``: ``sent``, ``delivered``, ``lost``, ``bursts`` (runs of
    consecutive losses), ``longest_burst``, ``held`` (FIFO: delayed behind an earlier message),
    ``overtaken`` (reorder: arrived before an earlier message)."""

    def __init__(self, params: LinkParams, seed):
        params.validate()
        self.params = params
        sequence = seed
        if not isinstance(seed, np.random.SeedSequence):
            sequence = np.random.SeedSequence(seed)
        loss_seq, delay_seq = sequence.spawn(2)
        self._loss_rng = np.random.Generator(np.random.PCG64(loss_seq))
        self._delay_rng = np.random.Generator(np.random.PCG64(delay_seq))
        self.bad = False  # Gilbert-Elliott state (starts good)
        self.counters = dict.fromkeys(COUNTERS, 0)
        self._run = 0  # current run of consecutive losses
        self._last_send = -math.inf
        self._last_arrival = -math.inf  # latest arrival so far (FIFO hold, overtaking)

    def _lost(self) -> bool:
        """Whether the message now sent is lost (and the Gilbert-Elliott chain's step)."""
        p = self.params
        if p.loss_model == 'bernoulli':
            return bool(self._loss_rng.random() < p.loss_prob)
        if p.loss_model == 'gilbert_elliott':
            u_loss, u_step = self._loss_rng.random(2)
            lost = bool(u_loss < (p.ge_loss_bad if self.bad else p.ge_loss_good))
            if self.bad:
                self.bad = not bool(u_step < p.ge_p_bad_good)
            else:
                self.bad = bool(u_step < p.ge_p_good_bad)
            return lost
        return False

    def _jitter(self) -> float:
        """One draw of J (zero mean, standard deviation jitter_s, bounded)."""
        p = self.params
        if p.jitter_s == 0.0:
            return 0.0
        if p.jitter_distribution == 'uniform':
            half = JITTER_BOUND['uniform'] * p.jitter_s
            return float(self._delay_rng.uniform(-half, half))
        while True:  # rejection: a normal draw inside the truncation
            z = float(self._delay_rng.standard_normal())
            if abs(z) <= NORMAL_TRUNCATION:
                return p.jitter_s * z / NORMAL_STD_TRUNCATED

    def transmit(self, t_send_s: float) -> float | None:
        """Arrival time [s] of a message sent at ``t_send_s``, or None if it is lost. Send times
        must not decrease (ValueError otherwise: the FIFO rule compares with the previous one)."""
        if t_send_s < self._last_send:
            raise ValueError(
                f'link: send time {t_send_s!r} s is before the previous one {self._last_send!r} s'
            )
        self._last_send = t_send_s
        counters = self.counters
        counters['sent'] += 1
        if self._lost():
            counters['lost'] += 1
            self._run += 1
            if self._run == 1:
                counters['bursts'] += 1
            counters['longest_burst'] = max(counters['longest_burst'], self._run)
            return None
        self._run = 0
        counters['delivered'] += 1
        arrival = t_send_s + max(0.0, self.params.delay_s + self._jitter())
        if arrival < self._last_arrival:
            if self.params.reorder:
                counters['overtaken'] += 1
            else:
                counters['held'] += 1
                arrival = self._last_arrival
        self._last_arrival = max(self._last_arrival, arrival)
        return arrival


class TimedQueue:
    """Messages held until their arrival time: ``push(arrival, item)``, ``pop_due(now)`` gives
    the items due by ``now`` in arrival order (equal arrivals in the order pushed)."""

    def __init__(self):
        import heapq

        self._heap: list = []
        self._push, self._pop = heapq.heappush, heapq.heappop
        self._n = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, arrival: float, item) -> None:
        self._push(self._heap, (arrival, self._n, item))
        self._n += 1

    def next_arrival(self) -> float | None:
        """The earliest arrival held, None if empty."""
        return self._heap[0][0] if self._heap else None

    def pop_due(self, now: float) -> list:
        """(arrival, item) of every item due by ``now``, earliest first, removed from the
        queue."""
        out = []
        heap = self._heap
        while heap and heap[0][0] <= now:
            arrival, _n, item = self._pop(heap)
            out.append((arrival, item))
        return out


# ----- the link node's settings (pure; the node is quad_ftc_experiment.nodes.link) ---------------
# The two relayed directions: (parameter prefix, table topic, from side, to side).
DIRECTIONS = (
    ('imu', 'imu', 'plant', 'controller'),
    ('thrust_cmd', 'rotors/thrust_cmd', 'controller', 'plant'),
)
_NAME_TOKEN = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


def valid_prefix(prefix: str) -> bool:
    """Whether ``prefix`` is '' or a ROS namespace: tokens of letters, digits and '_' (not
    starting with a digit) joined by '/', optionally absolute, no trailing '/'."""
    if prefix in ('', '/'):
        return True
    body = prefix[1:] if prefix.startswith('/') else prefix
    return all(_NAME_TOKEN.match(token) for token in body.split('/'))


def prefixed(prefix: str, name: str) -> str:
    """Table topic ``name`` under ``prefix`` (relative stays relative: it resolves under the
    node's namespace, as any relative topic does)."""
    if prefix in ('', '/'):
        return ('/' if prefix == '/' else '') + name
    return f'{prefix}/{name}'


@dataclass(frozen=True)
class LinkRelaySettings(ParamsBase):
    """Node-level parameters of the link node (each direction's impairment is a LinkParams under
    the prefix ``imu.`` or ``thrust_cmd.``)."""

    WHAT = 'link'

    plant_prefix: str = ''  # the plant's side: imu is taken and rotors/thrust_cmd given under
    #                                      it ('' = the node's namespace; relative or absolute)
    controller_prefix: str = 'link/controller'  # the controller's side: imu given and
    #                                      rotors/thrust_cmd taken under it
    seed: int = 0  # seed of both directions' draws (each gets its own stream)
    control_qos: str = 'reliable'  # reliability of the node's imu and rotors/thrust_cmd
    #                                      endpoints: 'reliable' (the table's) | 'best_effort'
    relay_unimpaired: bool = False  # relay even with no impairment in either direction (the
    #                                      relay's own cost); false: refuse to start
    diagnostics_period_s: float = 1.0  # counters on diagnostics every this wall time [s]

    def validate(self) -> None:
        w = self.WHAT
        for name in ('plant_prefix', 'controller_prefix'):
            value = getattr(self, name)
            require(
                valid_prefix(value),
                w,
                name,
                value,
                "'' or a ROS namespace such as 'link/controller' or '/ctrl' (no trailing '/')",
            )
        require(
            self.plant_prefix != self.controller_prefix,
            w,
            'controller_prefix',
            self.controller_prefix,
            f'a prefix other than plant_prefix={self.plant_prefix!r} (the relay would take '
            f'its own output)',
        )
        require(self.seed >= 0, w, 'seed', self.seed, 'an integer >= 0')
        require_control_qos(w, self.control_qos)
        require(
            self.diagnostics_period_s > 0,
            w,
            'diagnostics_period_s',
            self.diagnostics_period_s,
            'a number > 0 [s]',
        )


def direction_seeds(seed: int) -> tuple:
    """One SeedSequence per direction of :data:`DIRECTIONS`, spawned from ``seed``."""
    return tuple(np.random.SeedSequence(seed).spawn(len(DIRECTIONS)))

"""Headless closed loop: the same plant and controller cores as the ROS path, with no ROS.

Lockstep (the default): at step k (t_k = k / control_rate) the plant is sampled (IMU), the
controller answers, the plant holds that command for one control period -- the nodes' lockstep
protocol, so both paths compute the same flight (tests/test_equivalence.py).

Real time (``missed`` given): the plant node's latch rule (quad_ftc_sim.protocol.RealtimeLatch).
The command answering sample k-1 acts over [t_k, t_k+1) unless deadline k was missed; then the late
answer to sample j acts if ``late`` maps k to j, else the command acting so far is held; over
[t_0, t_1) every rotor holds ``initial_rotor_thrust``. The controller steps every sample but those
in ``unstepped`` (lost on a link, or overtaken there). With what a real-time run recorded (the
plant's status ``missed_steps`` and ``late_latches``; the link's lost and overtaken samples), this
is that run's flight, locally or across a link.

Over a link (``link`` given: a pair of link directions, e.g.
:class:`quad_ftc_common.link.LinkDirection`, for the IMU and for the commands, in sim time): sample
k is sent at t_k and reaches the controller at the time its direction gives (or never: a lost
sample does not step the controller, which sends nothing for it); the controller answers each
sample when it arrives, older than the newest it stepped excepted (ignored, as
:class:`quad_ftc_common.lockstep.StampPolicy` does), and the answer crosses the command direction.
At each deadline t_k the plant applies the newest command (by the stamp of its sample) received by
t_k (within a nanosecond), and otherwise holds the last one; before any, ``initial_rotor_thrust``.
A round-trip delay d (both directions) thus makes a command act ceil(d / T) control periods late,
and a link with neither delay nor loss flies the lockstep flight exactly. (This is the real-time
plant node's latch rule in sim time: the newest command received by the deadline.)

The controller is duck-typed (``update(t, q_wxyz, omega)`` returning an object with ``thrust``):
the simulator never imports the controller package. A controller with ``set_true_lambda`` (the
``oracle`` reference) is given the plant's true lambda at each sample time before its update
(``Plant.true_lambda``): the value in force over the interval the answer acts on.
"""

from __future__ import annotations

import numpy as np

from quad_ftc_common.link import TimedQueue

ARRIVAL_TOLERANCE_S = 1e-9  # a message arrives by a deadline within the stamps' resolution [s]


def run_closed_loop(
    plant,
    controller,
    duration: float,
    control_rate: float,
    record_every: int = 1,
    missed=None,
    link=None,
    late=None,
    unstepped=(),
) -> dict:
    """Run for ``duration`` [s]; returns arrays sampled every ``record_every`` control steps:
    t, q_wxyz (true), omega (true), imu_q_wxyz, imu_omega, thrust_cmd (the controller's answer),
    rotor_thrust, and from the controller output every field that is an array or float (prefixed
    ``ctrl_``). ``missed``: None for lockstep, else the set of missed deadlines of a real-time run
    (empty: none missed), with ``late`` ({k: j} or [[k, j], ...]: the late answers that took over)
    and ``unstepped`` (samples the controller never stepped); see :func:`run_realtime`.
    ``link``: None, or (IMU direction, command direction) with
    ``transmit(t_send_s) -> t_arrive_s | None`` (see :func:`run_over_link` for what it returns)."""
    if link is not None:
        if missed is not None:
            raise ValueError('run_closed_loop: missed and link exclude each other')
        return run_over_link(plant, controller, duration, control_rate, link, record_every)
    if missed is not None:
        return run_realtime(
            plant, controller, duration, control_rate, missed, late, unstepped, record_every
        )
    period = 1.0 / control_rate
    n_steps = int(round(duration * control_rate))
    rows: dict[str, list] = {}
    set_true_lambda = getattr(controller, 'set_true_lambda', None)

    def rec(key, value):
        rows.setdefault(key, []).append(value)

    for k in range(n_steps + 1):
        sample = plant.measure(period)
        if set_true_lambda is not None:
            set_true_lambda(plant.true_lambda(sample.t))
        out = controller.update(sample.t, sample.q_wxyz, sample.omega)
        if k % record_every == 0:
            record_state(rec, plant, sample)
            rec('thrust_cmd', np.asarray(out.thrust, dtype=float))
            rec('rotor_thrust', plant.rotor_thrust)
            for name, value in out._asdict().items():
                if name not in ('t', 'thrust'):
                    rec('ctrl_' + name, value)
        if k < n_steps:
            plant.step(out.thrust, period)
    return {k: np.asarray(v) for k, v in rows.items()}


def run_realtime(
    plant,
    controller,
    duration: float,
    control_rate: float,
    missed,
    late=None,
    unstepped=(),
    record_every: int = 1,
    controller_inputs=None,
) -> dict:
    """The flight of a real-time run from what it recorded (module docstring): ``missed``, the
    missed deadlines; ``late``, {k: j} (or [[k, j], ...]) for those at which the late answer to
    sample j took over; ``unstepped``, the samples the controller never stepped;
    ``controller_inputs(k, sample) -> (t, q, w)``, what the controller is given of sample k (the
    node's stamp conversion and input check, to replay a node's flight to the last bit; default
    the sample's own fields). Returns what
    :func:`run_over_link` returns: per recorded step the state rows, thrust_cmd (the command acting
    over [t_k, t_k+1)), cmd_sample_k (the sample it answers, -1 before any) and rotor_thrust; per
    controller step stepped_k and the output fields (``ctrl_`` prefixed). A record that names an
    answer the controller never gave (to an unstepped or a later sample) is a ValueError."""
    period = 1.0 / control_rate
    n_steps = int(round(duration * control_rate))
    missed, unstepped, late = frozenset(missed), frozenset(unstepped), dict(late or {})
    loop = _ControllerSteps(plant, controller, controller_inputs)
    answers: dict[int, list] = {}  # sample k -> the controller's answer to it
    applied, applied_k = [plant.params.initial_rotor_thrust] * 4, -1
    rows: dict[str, list] = {}

    def rec(key, value):
        rows.setdefault(key, []).append(value)

    for k in range(n_steps + 1):
        sample = plant.measure(period)
        take = None if k == 0 else late.get(k) if k in missed else k - 1
        if take is not None:
            if take not in answers or take <= applied_k:
                raise ValueError(f'run_realtime: deadline {k} applies no answer to sample {take}')
            applied, applied_k = answers.pop(take), take
            for older in [j for j in answers if j < take]:
                del answers[older]
        if k not in unstepped:
            answers[k] = list(loop.step(k, sample).thrust)
        if k % record_every == 0:
            record_state(rec, plant, sample)
            rec('thrust_cmd', np.asarray(applied, dtype=float))
            rec('cmd_sample_k', applied_k)
            rec('rotor_thrust', plant.rotor_thrust)
        if k < n_steps:
            plant.step(applied, period)
    rows.update(loop.outputs)
    return {k: np.asarray(v) for k, v in rows.items()}


def record_state(rec, plant, sample) -> None:
    """The rows every flight records per kept step: the sample time, the true state and the
    sample the controller was sent."""
    rec('t', sample.t)
    rec('q_wxyz', plant.q_wxyz)
    rec('omega', plant.omega)
    rec('imu_q_wxyz', sample.q_wxyz)
    rec('imu_omega', sample.omega)


class _ControllerSteps:
    """The controller's steps of a flight that does not step it on every sample, with its
    outputs per step (``stepped_k`` and the ``ctrl_`` fields). ``inputs(k, sample) -> (t, q, w)``:
    what the controller is given of sample k (default: the sample's own fields)."""

    def __init__(self, plant, controller, inputs=None):
        self.plant, self.controller = plant, controller
        self.inputs = inputs
        self.set_true_lambda = getattr(controller, 'set_true_lambda', None)
        self.outputs: dict[str, list] = {}

    def step(self, k: int, sample):
        if self.set_true_lambda is not None:
            self.set_true_lambda(self.plant.true_lambda(sample.t))
        if self.inputs is None:
            out = self.controller.update(sample.t, sample.q_wxyz, sample.omega)
        else:
            out = self.controller.update(*self.inputs(k, sample))
        self.outputs.setdefault('stepped_k', []).append(k)
        for name, value in out._asdict().items():
            if name not in ('t', 'thrust'):
                self.outputs.setdefault('ctrl_' + name, []).append(value)
        return out


class _OverLink(_ControllerSteps):
    """The state of a flight over a link (see the module docstring)."""

    def __init__(self, plant, controller, link):
        super().__init__(plant, controller)
        self.imu_link, self.cmd_link = link
        self.to_controller, self.to_plant = TimedQueue(), TimedQueue()
        self.applied = [plant.params.initial_rotor_thrust] * 4  # acting over [t_k, t_k+1)
        self.applied_k = -1  # the sample the applied command answers (-1: none yet)
        self.stepped_k = -1  # the newest sample the controller stepped

    def send_sample(self, k: int, sample) -> bool:
        """Sample k onto the IMU direction; False if it is lost."""
        arrival = self.imu_link.transmit(sample.t)
        if arrival is not None:
            self.to_controller.push(arrival, (k, sample))
        return arrival is not None

    def controller_takes(self, deadline: float) -> None:
        """The controller answers every sample arrived by ``deadline``, in arrival order."""
        for arrival, (k, sample) in self.to_controller.pop_due(deadline):
            if k <= self.stepped_k:  # overtaken by a newer sample: ignored
                continue
            out = self.step(k, sample)
            self.stepped_k = k
            at_plant = self.cmd_link.transmit(arrival)
            if at_plant is not None:
                self.to_plant.push(at_plant, (k, list(out.thrust)))

    def plant_latches(self, deadline: float) -> None:
        """The newest command received by ``deadline`` acts from it on."""
        for _arrival, (k, thrust) in self.to_plant.pop_due(deadline):
            if k > self.applied_k:
                self.applied, self.applied_k = thrust, k


def run_over_link(
    plant, controller, duration: float, control_rate: float, link, record_every: int = 1
) -> dict:
    """The flight over ``link`` = (IMU direction, command direction) in sim time (module
    docstring). Returns per recorded step t, q_wxyz, omega, imu_q_wxyz, imu_omega (the sample
    measured at t_k, delivered or not), imu_lost (sample k lost), thrust_cmd (the command acting
    over [t_k, t_k+1)), cmd_sample_k (the sample it answers, -1 before any), rotor_thrust; and per
    controller step stepped_k (the sample it stepped) and the output fields (``ctrl_``
    prefixed)."""
    period = 1.0 / control_rate
    n_steps = int(round(duration * control_rate))
    loop = _OverLink(plant, controller, link)
    rows: dict[str, list] = {}

    def rec(key, value):
        rows.setdefault(key, []).append(value)

    for k in range(n_steps + 1):
        sample = plant.measure(period)
        delivered = loop.send_sample(k, sample)
        deadline = sample.t + ARRIVAL_TOLERANCE_S
        loop.controller_takes(deadline)
        loop.plant_latches(deadline)
        if k % record_every == 0:
            record_state(rec, plant, sample)
            rec('imu_lost', not delivered)
            rec('thrust_cmd', np.asarray(loop.applied, dtype=float))
            rec('cmd_sample_k', loop.applied_k)
            rec('rotor_thrust', plant.rotor_thrust)
        if k < n_steps:
            plant.step(loop.applied, period)
    rows.update(loop.outputs)
    return {k: np.asarray(v) for k, v in rows.items()}

"""The prediction error of a plant over short horizons (multiple shooting) on a recorded flight.

The plant of quad_ftc_sim.plant, written for many horizons at once:

* The rotor chain (clamp -> transport delay -> first-order lag, spin-up/spin-down -> thrust scale
  -> fault) does not depend on the body's state, so it is simulated once per candidate over the
  whole flight, from the recorded commands, exactly as the plant does it: the lag in closed form
  per sub-step, the fault as quad_ftc_fault's affine map (through the plant's own ScaledThrust),
  the torques tau = L f' + tau_d (eq. 3) at the start, middle and end of each sub-step.
* The body rate then follows eq. (1), J omega' = -omega x J omega + tau, with the plant's RK4 at
  its sub-step; the attitude does not enter it. Each horizon of ``horizon`` control steps starts
  from the recorded rate at its first step (the truth when the bag has it, else the gyro) and is
  compared with the recorded rate at each following step: the prediction error.
* Where the bag has ``rotors/state``, the rotors' actual thrust at each t_k is compared with the
  rotor chain's too (an output error: the chain is open loop).

:meth:`ShootingProblem.residuals` returns the weighted residual vector r (cost = sum r^2) and the
horizon each element belongs to (the clusters of the covariance, calibrate.uncertainty).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from quad_ftc_common.rotor_geometry import thrust_map

DEFAULT_HORIZON = 20  # control steps per shooting horizon (40 ms at 500 Hz: a few rotor lags)


@dataclass(frozen=True)
class RotorChain:
    """What the rotor chain of one candidate needs (PlantParams' meaning)."""

    tau_up: float  # [s]; 0 = ideal
    tau_down: float  # [s]; <= 0 = as tau_up
    delay: int  # control steps
    scale: tuple  # 4 factors
    thrust_min: float  # [N]
    thrust_max: float  # [N]
    initial: float  # [N]
    substeps: int  # plant sub-steps per control step
    plant_rate: float  # [Hz]


def _applier(chain: RotorChain, schedule_json: str):
    from quad_ftc_fault.faults import FaultApplier, FaultSchedule
    from quad_ftc_sim.plant import ScaledThrust

    applier = FaultApplier(
        FaultSchedule.from_json(schedule_json), chain.thrust_min, chain.thrust_max
    )
    scale = tuple(float(x) for x in chain.scale)
    return applier if scale == (1.0, 1.0, 1.0, 1.0) else ScaledThrust(applier, scale)


def applied_commands(cmd: np.ndarray, chain: RotorChain) -> np.ndarray:
    """(K, 4) the command acting over [t_k, t_k+1): clamped, then ``delay`` steps late (the
    plant's queue starts full of the initial thrust)."""
    u = np.clip(np.asarray(cmd, dtype=float), chain.thrust_min, chain.thrust_max)
    if chain.delay <= 0:
        return u
    head = np.full((min(chain.delay, len(u)), 4), chain.initial)
    return np.vstack([head, u[: len(u) - chain.delay]])[: len(u)]


def _lag_factors(chain: RotorChain) -> tuple:
    """(up_half, up_full, down_half, down_full): exp(-h/2 / tau), exp(-h / tau) of the sub-step h
    for the spin-up and spin-down time constants (0 for an ideal rotor)."""
    if chain.tau_up == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    h = 1.0 / chain.plant_rate
    down = chain.tau_down if chain.tau_down > 0 else chain.tau_up
    return (
        math.exp(-0.5 * h / chain.tau_up),
        math.exp(-h / chain.tau_up),
        math.exp(-0.5 * h / down),
        math.exp(-h / down),
    )


def motor_thrusts(u: np.ndarray, chain: RotorChain) -> tuple:
    """(start, half, end) (K n, 4): the motor thrust (before scale and fault) at the start, middle
    and end of each sub-step under the commands ``u`` (K, 4) held per control step, the lag in
    closed form with spin-up or spin-down chosen per rotor at each sub-step start (as the plant).

    Under a held command the thrust moves towards it without crossing, so the choice made at a
    control step's start holds for all its sub-steps: the recursion runs once per control step,
    m_k+1 = u_k + (m_k - u_k) exp(-n h / tau), and the sub-steps follow in closed form."""
    n = chain.substeps
    if chain.tau_up == 0.0:  # the ideal rotor follows the command at once
        u_sub = np.repeat(u, n, axis=0)
        return u_sub, u_sub, u_sub
    up_half, up_full, down_half, down_full = _lag_factors(chain)
    up_step, down_step = up_full**n, down_full**n
    m_k = np.empty_like(u)
    for rotor in range(4):
        m = chain.initial
        seq = []
        append = seq.append
        for uk in u[:, rotor].tolist():  # the recursion: one control step after the other
            append(m)
            m = uk + (m - uk) * (up_step if uk >= m else down_step)
        m_k[:, rotor] = seq
    rising = u >= m_k
    full = np.where(rising, up_full, down_full)
    half = np.where(rising, up_half, down_half)
    powers = full[:, None, :] ** np.arange(n + 1)[None, :, None]  # (K, n + 1, 4)
    gap = (m_k - u)[:, None, :]
    at = u[:, None, :] + gap * powers  # the thrust at the n + 1 sub-step boundaries of step k
    start = at[:, :n].reshape(-1, 4)
    end = at[:, 1:].reshape(-1, 4)
    u_sub = np.repeat(u, n, axis=0)
    return start, u_sub + (start - u_sub) * np.repeat(half, n, axis=0), end


def fault_maps(schedule_json: str, chain: RotorChain, n_sub: int):
    """(gain, offset) (J, 4) of the schedule at each sub-step start, when they do not depend on
    the thrust (no ``stuck`` entry), else None."""
    from quad_ftc_fault.faults import FaultApplier, FaultSchedule

    schedule = FaultSchedule.from_json(schedule_json)
    if any(e.pattern == 'stuck' for e in schedule.entries):
        return None
    applier = FaultApplier(schedule, chain.thrust_min, chain.thrust_max)
    zero = [0.0] * 4
    maps = [applier.affine(j / chain.plant_rate, zero) for j in range(n_sub)]
    return np.array([g for g, _ in maps]), np.array([o for _, o in maps])


def rotor_chain(cmd: np.ndarray, chain: RotorChain, schedule_json: str, maps=None) -> tuple:
    """(fa, fb, fc, f_out): the actual thrusts (K n, 4) at the start, middle and end of each
    sub-step, and (K, 4) at each t_k (what rotors/state carries; the initial thrust at t_0).
    ``maps``: :func:`fault_maps` of the schedule (computed when not given); with a ``stuck``
    entry, :func:`rotor_chain_stepwise`."""
    n = chain.substeps
    if maps is None:
        maps = fault_maps(schedule_json, chain, len(cmd) * n)
    if maps is None:
        return rotor_chain_stepwise(cmd, chain, schedule_json)
    gain, offset = maps
    gain = gain * np.asarray(chain.scale, dtype=float)  # f' = fault(s m) = g s m + o
    fa, fb, fc = (gain * m + offset for m in motor_thrusts(applied_commands(cmd, chain), chain))
    f_out = np.vstack([np.full((1, 4), chain.initial), fc[n - 1 :: n][:-1]])
    return fa, fb, fc, f_out


def rotor_chain_stepwise(cmd: np.ndarray, chain: RotorChain, schedule_json: str) -> tuple:
    """:func:`rotor_chain` one sub-step after the other through the fault's affine map of each
    (for faults that depend on the thrust, e.g. ``stuck``, which keeps f(t_f))."""
    u_all = applied_commands(cmd, chain).tolist()
    n = chain.substeps
    affine = _applier(chain, schedule_json).affine
    up_half, up_full, down_half, down_full = _lag_factors(chain)
    m = [chain.initial] * 4
    fa, fb, fc = [], [], []
    step = 0
    for u in u_all:
        for _ in range(n):
            gain, offset = affine(step / chain.plant_rate, m)
            if chain.tau_up == 0.0:
                m = list(u)
                half = m
            else:
                lags = [
                    (up_half, up_full) if ui >= mi else (down_half, down_full)
                    for ui, mi in zip(u, m)
                ]
                fa.append([g * x + o for g, x, o in zip(gain, m, offset)])
                half = [ui + (mi - ui) * e[0] for ui, mi, e in zip(u, m, lags)]
                m = [ui + (mi - ui) * e[1] for ui, mi, e in zip(u, m, lags)]
            if chain.tau_up == 0.0:
                fa.append([g * x + o for g, x, o in zip(gain, m, offset)])
            fb.append([g * x + o for g, x, o in zip(gain, half, offset)])
            fc.append([g * x + o for g, x, o in zip(gain, m, offset)])
            step += 1
    fa, fb, fc = np.array(fa), np.array(fb), np.array(fc)
    f_out = np.vstack([np.full((1, 4), chain.initial), fc[n - 1 :: n][:-1]])
    return fa, fb, fc, f_out


def _omega_dot(w: tuple, tau: tuple, inertia: tuple) -> tuple:
    """Eq. (1) per component, for arrays of many horizons: (tau - omega x J omega) / J."""
    wx, wy, wz = w
    jx, jy, jz = inertia
    hx, hy, hz = jx * wx, jy * wy, jz * wz
    return (
        (tau[0] - (wy * hz - wz * hy)) / jx,
        (tau[1] - (wz * hx - wx * hz)) / jy,
        (tau[2] - (wx * hy - wy * hx)) / jz,
    )


def shoot(
    omega0: np.ndarray,
    starts: np.ndarray,
    horizon: int,
    torques: tuple,
    inertia,
    substeps: int,
    plant_rate: float,
) -> np.ndarray:
    """(S, horizon, 3): the body rate at the ``horizon`` control steps after each start k0 (rows
    of ``starts``), from ``omega0`` (S, 3) at t_k0, under the sub-step torques ``torques`` =
    (ta, tb, tc) (K n, 3) with the plant's RK4 (stage torques: start, middle twice, end)."""
    h = 1.0 / plant_rate
    stage = [np.ascontiguousarray(t.T) for t in torques]  # (3, K n): one row per axis
    inertia = tuple(float(j) for j in inertia)
    w = tuple(np.array(omega0[:, i], dtype=float) for i in range(3))
    out = np.empty((3, horizon, len(starts)))
    for j in range(horizon):
        for sub in range(substeps):
            i = (starts + j) * substeps + sub
            ta, tb, tc = (t[:, i] for t in stage)
            a = _omega_dot(w, ta, inertia)
            b = _omega_dot(tuple(x + 0.5 * h * d for x, d in zip(w, a)), tb, inertia)
            c = _omega_dot(tuple(x + 0.5 * h * d for x, d in zip(w, b)), tb, inertia)
            e = _omega_dot(tuple(x + h * d for x, d in zip(w, c)), tc, inertia)
            w = tuple(
                x + (h / 6.0) * (da + 2.0 * db + 2.0 * dc + de)
                for x, da, db, dc, de in zip(w, a, b, c, e)
            )
        for axis in range(3):
            out[axis, j] = w[axis]
    return out.transpose(2, 1, 0)


@dataclass
class ShootingProblem:
    """The recorded flight and the fixed plant parameters; :meth:`residuals` of candidates.

    ``reference_omega``: the rates the horizons start from and are compared with (truth or
    gyro, the gyro bias removed); ``rotor_thrust``: rotors/state's thrust or None; ``plant``: the
    bag's plant parameters, on which a candidate's values (PlantParams names) are laid.
    """

    cmd: np.ndarray  # (K, 4) [N]
    reference_omega: np.ndarray  # (K, 3) [rad/s]
    rotor_thrust: np.ndarray | None  # (K, 4) [N]
    plant: dict
    schedule_json: str
    control_rate: float
    horizon: int = DEFAULT_HORIZON
    latch_steps: int = 0
    omega_scale: float = 1.0  # [rad/s] the omega residuals are divided by this
    thrust_scale_n: float = 1.0  # [N] the rotor residuals are divided by this

    @property
    def substeps(self) -> int:
        return int(round(float(self.plant['plant_rate']) / self.control_rate))

    @property
    def starts(self) -> np.ndarray:
        k = len(self.cmd)
        return np.arange(0, k - self.horizon, self.horizon, dtype=np.int64)

    def chain(self, values: dict) -> RotorChain:
        p = {**self.plant, **values}
        return RotorChain(
            float(p['motor_time_constant']),
            float(p['motor_time_constant_down']),
            int(p['command_delay_steps']) + self.latch_steps,
            tuple(float(x) for x in p.get('thrust_scale', (1.0,) * 4)),
            float(p['thrust_min']),
            float(p['thrust_max']),
            float(p['initial_rotor_thrust']),
            self.substeps,
            float(p['plant_rate']),
        )

    def predictions(self, values: dict) -> dict:
        """The candidate's rotor chain and the predicted rates of every horizon."""
        p = {**self.plant, **values}
        chain = self.chain(values)
        if not hasattr(self, '_maps'):  # the schedule's maps do not depend on the candidate
            self._maps = fault_maps(self.schedule_json, chain, len(self.cmd) * self.substeps)
        if self._maps is None:
            fa, fb, fc, f_out = rotor_chain_stepwise(self.cmd, chain, self.schedule_json)
        else:
            fa, fb, fc, f_out = rotor_chain(self.cmd, chain, self.schedule_json, self._maps)
        lmap = thrust_map(float(p['arm_length']), float(p['yaw_coefficient'])).T
        tau_d = np.asarray(p['disturbance_torque'], dtype=float)
        torques = tuple(f @ lmap + tau_d for f in (fa, fb, fc))
        inertia = np.asarray(p['inertia'], dtype=float)
        starts = self.starts
        omega = shoot(
            self.reference_omega[starts], starts, self.horizon, torques, inertia,
            self.substeps, chain.plant_rate,
        )  # fmt: skip
        return {'omega': omega, 'rotor_thrust': f_out, 'starts': starts}

    def residuals(self, values: dict) -> tuple[np.ndarray, np.ndarray]:
        """(r, cluster): the weighted residuals (cost = sum r^2; each channel's squares averaged,
        divided by its scale) and the horizon index of each element."""
        pred = self.predictions(values)
        starts, horizon = pred['starts'], self.horizon
        index = starts[:, None] + np.arange(1, horizon + 1)[None, :]
        e_omega = (pred['omega'] - self.reference_omega[index]) / self.omega_scale
        parts = [e_omega.ravel() / math.sqrt(e_omega.size)]
        clusters = [np.repeat(np.arange(len(starts)), horizon * 3)]
        if self.rotor_thrust is not None:
            e_rot = (pred['rotor_thrust'] - self.rotor_thrust) / self.thrust_scale_n
            parts.append(e_rot.ravel() / math.sqrt(e_rot.size))
            rows = np.minimum(np.arange(len(e_rot)) // horizon, max(len(starts) - 1, 0))
            clusters.append(np.repeat(rows, 4))
        return np.concatenate(parts), np.concatenate(clusters)

    def cost(self, values: dict) -> float:
        r, _ = self.residuals(values)
        value = float(r @ r)
        return value if math.isfinite(value) else math.inf

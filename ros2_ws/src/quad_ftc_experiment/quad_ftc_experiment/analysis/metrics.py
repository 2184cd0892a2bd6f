"""Attitude-error metrics of the paper's Table 1, as pure functions on numpy arrays.

No ROS, no bags: times ``t`` are in seconds, errors in degrees, quaternions scalar-first ``wxyz``
(the paper's q = [q0, qv]). Used by ``scripts/analyze_bag.py``, the launcher's summary and the
core tests.

Definitions (the paper, Section 4, gives the row names but not the formulas; ours are stated
here, and :func:`definitions` prints them in every report):

* error angle of a quaternion error e: ``2 acos(|e0|)`` (the rotation angle of e, in [0, 180]);
  e = q_d^-1 (x) q, q_d the controller's reference at each sample time (constant: its
  ``q_desired_wxyz``; moving: q_d(t) of :mod:`quad_ftc_control.reference`).
* Euler angles: roll/pitch/yaw of the error rotation, ZYX (yaw-pitch-roll) convention.
* MAX offset after a fault: max over the window [t_fault, next fault or end of data) of |error|
  (for several columns, of the largest column).
* regulating time after a fault: time from t_fault until the error enters the band (default
  1 deg) for good, i.e. the last exit from the band plus the time to come back, within
  [t_fault, min(next fault, t_fault + horizon, end of data)); ``inf`` (shown ``>H s``) if the error
  is outside the band at the end of that window. The crossing is linearly interpolated.
* RMS over [t0, t1]: sqrt of the sample mean of err**2 (for several columns, of the row norm
  squared). Uniform sampling assumed, as in a fixed-rate rig. Table 1's RMS row is the largest of
  the roll, pitch and yaw RMS (like its MAX row, the worst axis); the RMS of the error angle, which
  is about the norm of the three, is given beside it.
* RMS windows: the paper's 85-115 s and 130-160 s are its fault times 80 s and 125 s plus
  5..35 s; we derive them as t_fault + 5 .. t_fault + 35 s (cut at the next fault and at the end
  of data) so they generalise to any scenario.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math

import numpy as np

# Rotation angle 2 acos(|e0|) [deg] of (error) quaternions, shape (..., 4) -> (...), each
# normalised first (q and -q give the same angle): the one implementation, shared with the nodes.
from quad_ftc_common.quaternion import error_angle_deg_array as quat_error_angle_deg  # noqa: E402
from quad_ftc_common.quaternion import quat_conjugate_wxyz, quat_multiply_wxyz_array
from quad_ftc_control.reference import AttitudeReference, ReferenceParams

# -- the paper's Table 1 --------------------------------------------------------------------------
PAPER_FAULT_TIMES = (80.0, 125.0)  # s, eq. (63)
RMS_OFFSETS = (5.0, 35.0)  # s after each fault: 80 -> 85..115, 125 -> 130..160
DEFAULT_BAND = 1.0  # deg, regulating band
DEFAULT_HORIZON = 10.0  # s, regulating-time horizon (the paper reports '>10 s')
EULER_AXES = ('roll', 'pitch', 'yaw')  # the columns of euler_zyx_deg, in order

ROW_NAMES = (
    '1st MAX offset',
    '2nd MAX offset',
    '1st Regulating time',
    '2nd Regulating time',
    '1st RMS errors',
    '2nd RMS errors',
)

# (value, unit, as printed in the paper). inf = the paper's '>10 s'.
PAPER_TABLE1 = {
    'iifc': {  # "Proposed controller"
        '1st MAX offset': (7.0, 'deg', '7°'),
        '2nd MAX offset': (22.0, 'deg', '22°'),
        '1st Regulating time': (3.0, 's', '3 s'),
        '2nd Regulating time': (math.inf, 's', '>10 s'),
        '1st RMS errors': (0.7350, 'deg', '0.7350°'),
        '2nd RMS errors': (2.1701, 'deg', '2.1701°'),
    },
    'smc': {  # "Standard SMC"
        '1st MAX offset': (15.0, 'deg', '15°'),
        '2nd MAX offset': (25.0, 'deg', '25°'),
        '1st Regulating time': (8.0, 's', '8 s'),
        '2nd Regulating time': (math.inf, 's', '>10 s'),
        '1st RMS errors': (2.0677, 'deg', '2.0677°'),
        '2nd RMS errors': (3.7611, 'deg', '3.7611°'),
    },
}
PAPER_CONTROLLER_NAMES = {'iifc': 'Proposed controller', 'smc': 'Standard SMC'}


# -- quaternion helpers ---------------------------------------------------------------------------
def _as_quat(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f'quaternion array must have last dimension 4 (wxyz), got {q.shape}')
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid='ignore', divide='ignore'):
        return q / n


def error_quaternion_wxyz(q_wxyz, q_desired_wxyz) -> np.ndarray:
    """e = q_d^-1 (x) q of eq. (12) for attitudes (N, 4) against one desired attitude (4,), or one
    per row (N, 4), all wxyz: the rotation of {B} relative to {B_d} (q_d is normalised first;
    q_d^-1 = q_d*)."""
    d = np.asarray(q_desired_wxyz, dtype=float)
    if d.ndim == 1:
        return quat_multiply_wxyz_array(quat_conjugate_wxyz(d / np.linalg.norm(d)), q_wxyz)
    unit = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return quat_multiply_wxyz_array(quat_conjugate_wxyz(unit), q_wxyz)


IDENTITY_WXYZ = (1.0, 0.0, 0.0, 0.0)  # the paper's q_d = [1 0 0 0]


def desired_attitudes_wxyz(controller_params, t):
    """q_d the error is measured from at the sample times ``t`` [s], from a controller's
    parameters (a run's effective ones): its ``q_desired_wxyz`` as a list (4) for the constant
    reference (the paper's [1 0 0 0] for a core without one), else q_d(t) of its moving
    reference, an array (N, 4) (:class:`quad_ftc_control.reference.AttitudeReference`)."""
    params = controller_params or {}
    q_d = list(params.get('q_desired_wxyz') or IDENTITY_WXYZ)
    if params.get('reference_kind', 'constant') == 'constant':
        return q_d
    names = set(ReferenceParams.__dataclass_fields__)
    reference = AttitudeReference(
        ReferenceParams.from_mapping({k: v for k, v in params.items() if k in names}), q_d
    )
    return np.array([reference.at(float(ti)).q_wxyz for ti in np.asarray(t, dtype=float)])


def euler_zyx_deg(q_wxyz) -> np.ndarray:
    """Roll, pitch, yaw [deg] (ZYX convention) of quaternions wxyz, shape (..., 4) -> (..., 3).

    q = Rz(yaw) Ry(pitch) Rx(roll); invariant under q -> -q. Pitch is clipped to [-90, 90].
    """
    q = _as_quat(q_wxyz)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.degrees(np.stack([roll, pitch, yaw], axis=-1))


def quat_from_euler_zyx_deg(roll, pitch, yaw) -> np.ndarray:
    """Quaternion wxyz of q = Rz(yaw) Ry(pitch) Rx(roll), angles in deg (inverse of
    euler_zyx_deg)."""
    r, p, y = (np.radians(np.asarray(a, dtype=float)) / 2.0 for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


# -- windows --------------------------------------------------------------------------------------
def _abs_max_cols(err) -> np.ndarray:
    e = np.abs(np.asarray(err, dtype=float))
    return e if e.ndim == 1 else e.reshape(e.shape[0], -1).max(axis=1)


def _check(t, err):
    t = np.asarray(t, dtype=float)
    err = np.asarray(err, dtype=float)
    if t.ndim != 1 or err.shape[0] != t.shape[0]:
        raise ValueError(f't must be (N,) and err (N, ...); got {t.shape} and {err.shape}')
    return t, err


def fault_windows(fault_times, t_end: float | None = None) -> list[tuple[float, float]]:
    """[t_fault_k, t_fault_{k+1}) windows (the last ends at ``t_end``, or inf)."""
    ft = sorted(float(x) for x in fault_times)
    ends = ft[1:] + [math.inf if t_end is None else float(t_end)]
    return list(zip(ft, ends))


def rms_windows(
    fault_times, t_end: float | None = None, offsets: tuple[float, float] = RMS_OFFSETS
) -> list[tuple[float, float]]:
    """RMS windows t_fault + offsets[0] .. t_fault + offsets[1], cut at the next fault and t_end.

    For the paper's faults (80, 125 s) and data to 160 s this gives (85, 115) and (130, 160).
    """
    out = []
    for tf, nxt in fault_windows(fault_times, t_end):
        out.append((tf + offsets[0], min(tf + offsets[1], nxt)))
    return out


# -- metrics --------------------------------------------------------------------------------------
def max_offset(t, err, t_fault: float, t_end: float | None = None) -> float:
    """Max |err| over [t_fault, t_end) (t_end None: to the end); nan if no sample in the window."""
    t, err = _check(t, err)
    m = t >= t_fault
    if t_end is not None:
        m &= t < t_end
    if not m.any():
        return math.nan
    return float(np.nanmax(_abs_max_cols(err[m])))


def regulating_time(
    t,
    err,
    t_fault: float,
    band: float = DEFAULT_BAND,
    t_end: float | None = None,
    horizon: float | None = None,
) -> float:
    """Time [s] after ``t_fault`` from which |err| stays within ``band`` until the window's end.

    The window is [t_fault, min(t_end, t_fault + horizon)); ``inf`` if |err| > band at its last
    sample (never settles within the window), 0 if it never leaves the band, nan if the window
    holds no sample. The band entry is interpolated linearly between samples.
    """
    t, err = _check(t, err)
    stop = math.inf if t_end is None else float(t_end)
    if horizon is not None:
        stop = min(stop, t_fault + float(horizon))
    m = (t >= t_fault) & (t < stop)
    if not m.any():
        return math.nan
    tw, ew = t[m], _abs_max_cols(err[m])
    out = ew > band
    if not out.any():
        return 0.0
    last = int(np.nonzero(out)[0][-1])
    if last == len(ew) - 1:
        return math.inf
    e0, e1 = ew[last], ew[last + 1]
    frac = (e0 - band) / (e0 - e1) if e0 != e1 else 1.0
    return float(tw[last] + frac * (tw[last + 1] - tw[last]) - t_fault)


def rms(t, err, t0: float, t1: float) -> float:
    """RMS of err over samples with t0 <= t <= t1 (row norm for several columns); nan if none."""
    t, err = _check(t, err)
    m = (t >= t0) & (t <= t1)
    if not m.any():
        return math.nan
    e = err[m]
    sq = e * e if e.ndim == 1 else (e.reshape(e.shape[0], -1) ** 2).sum(axis=1)
    return float(np.sqrt(np.nanmean(sq)))


# -- Table 1 --------------------------------------------------------------------------------------
def definitions(band: float = 1.0, horizon: float | None = 10.0) -> list[str]:
    """What :func:`table1` computes, row by row, as the report and the docs state it (one
    source)."""
    hz = f'{horizon:g} s' if horizon is not None else 'no horizon'
    return [
        'Error angle = 2 acos(|e0|) of the attitude error quaternion e (eq. 12); Euler angles = '
        'roll, pitch, yaw (ZYX) of the same rotation.',
        'Window of a fault = [its onset, the next onset or the end of data).',
        'MAX offset = the maximum over the window of the largest of |roll|, |pitch|, |yaw| '
        '(the worst axis; the error angle is in the details).',
        f'Regulating time = the time after the onset from which the error angle stays within '
        f'{band:g} deg (interpolated between samples), searched within {hz} (the paper reports '
        f'">10 s"); ">{hz}" if not settled by then, 0 if it never left the band.',
        'RMS errors = the largest of the roll, pitch and yaw root-mean-square values over '
        '[onset + 5 s, onset + 35 s] cut at the next onset and the end of data (the worst axis, '
        "as for MAX; the paper's 85-115 s and 130-160 s for its onsets at 80 s and 125 s); the "
        'RMS of the error angle is in the details.',
        'Sampling: every control step (500 Hz in the paper scenario); RMS is the sample mean.',
        'The paper gives the row names but no formulas; these are ours, applied identically to '
        'every run.',
    ]


def ordinal(k: int) -> str:
    """1 -> '1st', 2 -> '2nd', 3 -> '3rd', 11 -> '11th'."""
    if 10 <= k % 100 <= 20:
        return f'{k}th'
    return f'{k}' + {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th')


def format_value(value: float, unit: str, horizon: float | None = None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    if math.isinf(value):
        return f'>{horizon:g} s' if horizon is not None else 'not settled'
    if unit == 's':
        return f'{value:.2f} s'
    if 'RMS' in unit:
        return f'{value:.4f}°' if abs(value) >= 1e-3 else f'{value:.2e}°'
    return f'{value:.2f}°' if abs(value) >= 0.1 else f'{value:.3g}°'


@dataclass
class Row:
    """One row of Table 1 (value in deg or s; inf = did not settle within the horizon)."""

    name: str
    value: float
    unit: str
    text: str
    fault_time: float
    window: tuple[float, float]
    detail: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d['value'] = json_number(self.value)
        d['window'] = [json_number(x) for x in self.window]
        d['detail'] = {k: json_number(v) for k, v in self.detail.items()}
        return d


def json_number(x):
    """``x`` for JSON: infinities as the strings 'inf' / '-inf', NaN as None."""
    if isinstance(x, float) and math.isinf(x):
        return 'inf' if x > 0 else '-inf'
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def table1(
    t,
    euler_deg,
    angle_deg,
    fault_times,
    band: float = DEFAULT_BAND,
    horizon: float | None = DEFAULT_HORIZON,
    t_end: float | None = None,
    rms_offsets: tuple[float, float] = RMS_OFFSETS,
) -> list[Row]:
    """The paper's Table 1 rows for one run.

    Parameters
    ----------
    t : (N,) s
    euler_deg : (N, 3) deg
        Roll, pitch, yaw of the attitude error.
    angle_deg : (N,) deg
        Error angle 2 acos(|e0|).
    fault_times : sequence of s
        Fault onset times (from the bag's ``fault/schedule``).
    band, horizon : deg, s
        Regulating band and horizon (the paper reports '>10 s').
    t_end : s
        End of data (default: last sample).

    Returns
    -------
    list of Row
        For each fault k (in this order): k-th MAX offset (max |roll|,|pitch|,|yaw|; detail has
        each axis and the error angle), then k-th Regulating time (error angle vs band), then
        k-th RMS errors (largest per-axis RMS of roll/pitch/yaw over the derived window, the same
        "worst axis" reading as the MAX row; detail has each axis and the RMS of the error angle).
        Ordered like the paper: all MAX rows, then all regulating rows, then all RMS rows.
    """
    t, euler = _check(t, euler_deg)
    _, angle = _check(t, angle_deg)
    if t_end is None:
        t_end = float(t[-1]) if len(t) else 0.0
    windows = fault_windows(fault_times, t_end)
    rwins = rms_windows(fault_times, t_end, rms_offsets)
    max_rows, reg_rows, rms_rows = [], [], []
    for k, ((tf, te), (r0, r1)) in enumerate(zip(windows, rwins), start=1):
        max_rows.append(_max_offset_row(k, t, euler, angle, tf, te))
        reg_rows.append(_regulating_time_row(k, t, angle, tf, te, band, horizon))
        rms_rows.append(_rms_row(k, t, euler, angle, tf, r0, r1))
    return max_rows + reg_rows + rms_rows


def _max_offset_row(k: int, t, euler, angle, tf: float, te: float) -> Row:
    """The k-th MAX offset over the fault window [tf, te): the largest of the three axes; detail:
    each axis and the error angle."""
    axes = {a: max_offset(t, euler[:, i], tf, te) for i, a in enumerate(EULER_AXES)}
    axes['angle'] = max_offset(t, angle, tf, te)
    v = max(axes['roll'], axes['pitch'], axes['yaw'])
    return Row(f'{ordinal(k)} MAX offset', v, 'deg', format_value(v, 'deg'), tf, (tf, te), axes)


def _regulating_time_row(
    k: int, t, angle, tf: float, te: float, band: float, horizon: float | None
) -> Row:
    """The k-th regulating time of the error angle within the horizon; detail: the band, the
    horizon and the regulating time without the horizon (until the next fault)."""
    rt = regulating_time(t, angle, tf, band=band, t_end=te, horizon=horizon)
    rt_all = regulating_time(t, angle, tf, band=band, t_end=te, horizon=None)
    return Row(
        f'{ordinal(k)} Regulating time',
        rt,
        's',
        format_value(rt, 's', horizon),
        tf,
        (tf, min(te, tf + horizon) if horizon is not None else te),
        {
            'band_deg': band,
            'horizon_s': horizon if horizon is not None else math.inf,
            'until_next_fault': rt_all,
        },
    )


def _rms_row(k: int, t, euler, angle, tf: float, r0: float, r1: float) -> Row:
    """The k-th RMS errors over [r0, r1]: the largest per-axis RMS (nan for an empty window);
    detail: each axis and the RMS of the error angle."""
    det = {a: rms(t, euler[:, i], r0, r1) for i, a in enumerate(EULER_AXES)}
    det['angle'] = rms(t, angle, r0, r1)
    rv = max(det['roll'], det['pitch'], det['yaw'])
    if not r1 > r0:  # window empty (data end or next fault too close): no RMS
        rv = math.nan
    return Row(
        f'{ordinal(k)} RMS errors', rv, 'deg RMS', format_value(rv, 'deg RMS'), tf, (r0, r1), det
    )


def table1_from_quat(t, e_q_wxyz, fault_times, **kwargs) -> list[Row]:
    """:func:`table1` from error quaternions (N, 4) wxyz."""
    return table1(
        t, euler_zyx_deg(e_q_wxyz), quat_error_angle_deg(e_q_wxyz), fault_times, **kwargs
    )

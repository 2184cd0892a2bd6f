"""The calibration's optimiser: CMA-ES (the ``cma`` package) on the sweep engine's Dask client,
for any objective with a continuous part and, optionally, one integer searched exactly.

An objective (:class:`Objective`) is a picklable object with ``lower``, ``upper``, ``start``
(continuous dimensions, physical units), ``integers`` (the values of the profiled integer, or
``[None]``) and ``residuals(x, integer) -> (r, clusters)`` (cost = sum r^2; a least-squares
objective) or just ``cost(x, integer)``. ``--bag`` is one (calibrate.problem.BagObjective); a
published-metrics objective (``--target paper``) is another of the same shape.

Per integer value one CMA-ES runs in coordinates scaled to [0, 1] per dimension (the bounds), all
of them one generation at a time, each generation's candidates evaluated together on the workers.
The state after every generation goes to ``<out>/checkpoint.pkl``; a run started again with the
same inputs goes on from there. Determinism: CMA-ES's random stream is seeded from ``seed``, and
the costs come back in the order asked (Dask's gather), so a seed gives the same search.

A least-squares objective is then polished by Levenberg-Marquardt from each CMA-ES result (the
global search brings it near the minimum, Gauss-Newton steps converge there fast), with the
Jacobian by central differences on the workers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import math
import os
from pathlib import Path
import pickle
import sys

import numpy as np

CHECKPOINT = 'checkpoint.pkl'
SIGMA0 = 0.2  # CMA-ES's initial step, in the [0, 1]-scaled coordinates
JACOBIAN_STEP = 1e-4  # central-difference step, in the scaled coordinates
LM_TOLERANCE = 1e-6  # Levenberg-Marquardt stops when a step lowers the cost by less (relative)
LM_STEP_TOLERANCE = 1e-9  # or moves by less (of each bound range): a residual-free fit's end


def evaluate_cost(objective, x, integer) -> float:
    """The cost at ``x`` (physical units); inf where the objective fails or is not finite."""
    try:
        value = float(objective.cost(np.asarray(x, dtype=float), integer))
    except (ValueError, FloatingPointError, OverflowError):
        return math.inf
    return value if math.isfinite(value) else math.inf


def _evaluate_residuals(objective, x, integer):
    return objective.residuals(np.asarray(x, dtype=float), integer)[0]


@dataclass
class Search:
    """The search's state (what the checkpoint holds)."""

    fingerprint: str
    strategies: dict  # integer -> cma.CMAEvolutionStrategy
    history: list = field(default_factory=list)  # per generation: {integer: (best, median)}
    evaluations: int = 0

    @property
    def generation(self) -> int:
        return len(self.history)


def fingerprint(*parts) -> str:
    """A digest of what determines a search (a checkpoint of other inputs is not resumed)."""
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


def _scaled(objective, x) -> np.ndarray:
    lo, hi = np.asarray(objective.lower), np.asarray(objective.upper)
    return (np.asarray(x, dtype=float) - lo) / (hi - lo)


def _physical(objective, z) -> np.ndarray:
    lo, hi = np.asarray(objective.lower), np.asarray(objective.upper)
    z = np.asarray(z, dtype=float)[: len(lo)]  # (a one-dimensional search carries a dummy)
    return lo + np.clip(z, 0.0, 1.0) * (hi - lo)


def new_search(objective, seed: int, key: str, popsize: int | None, max_generations: int):
    import cma

    strategies = {}
    for i, integer in enumerate(objective.integers):
        options = {
            'bounds': [0.0, 1.0],
            'seed': seed * 1000 + i + 1,  # cma draws a time-based seed for 0
            'verbose': -9,
            'maxiter': max_generations,
            'tolx': 1e-6,
            'tolfun': 1e-14,
            'tolflatfitness': 20,
        }
        if popsize:
            options['popsize'] = popsize
        x0 = _scaled(objective, objective.start)
        if len(x0) == 1:  # cma needs two dimensions: a second one the objective ignores
            x0 = np.array([x0[0], 0.5])
        strategies[integer] = cma.CMAEvolutionStrategy(x0.tolist(), SIGMA0, options)
    return Search(key, strategies)


def load_checkpoint(out: Path, key: str) -> Search | None:
    path = out / CHECKPOINT
    if not path.exists():
        return None
    with path.open('rb') as f:
        search = pickle.load(f)
    return search if getattr(search, 'fingerprint', None) == key else None


def save_checkpoint(out: Path, search: Search) -> None:
    tmp = out / (CHECKPOINT + '.tmp')
    with tmp.open('wb') as f:
        pickle.dump(search, f)
    os.replace(tmp, out / CHECKPOINT)


def _progress(total: int, done: int, stream):
    from tqdm import tqdm

    tty = stream.isatty()
    return tqdm(
        total=total, initial=done, unit='gen', desc='calibrate', file=stream,
        mininterval=0.5 if tty else 15.0, dynamic_ncols=tty, ascii=not tty,
        bar_format='{desc}: generation {n_fmt}/{total_fmt}{postfix} [{elapsed}, ETA '
        '{remaining}]',
    )  # fmt: skip


def share(client, objective):
    """The objective on every worker (one scattered copy for the whole fit: scattering the same
    object again gives the same key, and releasing either future would cancel the other's
    tasks)."""
    return client.scatter(objective, broadcast=True)


def run_generations(
    client, objective, remote, search: Search, out: Path, stream=sys.stderr
) -> Search:
    """CMA-ES generations until every strategy stops (``remote``: :func:`share` of
    ``objective``); a checkpoint after each."""
    if all(es.stop() for es in search.strategies.values()):
        return search  # (a resumed search that had finished)
    limit = max(int(es.opts['maxiter']) for es in search.strategies.values())
    bar = _progress(limit, search.generation, stream)
    try:
        while True:
            active = {k: es for k, es in search.strategies.items() if not es.stop()}
            if not active:
                break
            asked = {k: es.ask() for k, es in active.items()}
            futures = {
                k: client.map(
                    evaluate_cost, [remote] * len(zs), [_physical(objective, z) for z in zs],
                    [k] * len(zs), pure=False,
                )
                for k, zs in asked.items()
            }  # fmt: skip
            row = {}
            for k, es in active.items():
                costs = client.gather(futures[k])
                es.tell(asked[k], costs)
                search.evaluations += len(costs)
                row[k] = (float(es.result.fbest), float(np.median(costs)))
            search.history.append(row)
            save_checkpoint(out, search)
            best_k = min(row, key=lambda k: row[k][0])
            bar.set_postfix_str(
                f'{search.evaluations} evaluations, best cost {row[best_k][0]:.4g}'
                + ('' if best_k is None else f' at {objective.integer_name} = {best_k}'),
                refresh=False,
            )
            bar.update(1)
    finally:
        bar.close()
    return search


def _difference_points(objective, x: np.ndarray, central: bool) -> tuple[list, list]:
    """The points of a difference Jacobian at ``x``: ``x`` first, then per dimension +h and -h
    (central) or the one of them inside the bounds (forward), h = JACOBIAN_STEP of its bound
    range; and the pairs (index of the upper point, of the lower point, their distance)."""
    width = np.asarray(objective.upper) - np.asarray(objective.lower)
    points, pairs = [np.asarray(x, dtype=float)], []
    for i in range(len(x)):
        h = JACOBIAN_STEP * width[i]
        plus, minus = min(x[i] + h, objective.upper[i]), max(x[i] - h, objective.lower[i])
        if not central:  # one side: the step that stays inside the bounds
            plus, minus = (plus, x[i]) if plus > x[i] else (x[i], minus)
        ends = []
        for value in (plus, minus):
            if value == x[i] and not central:
                ends.append(0)
                continue
            p = np.array(x, dtype=float)
            p[i] = value
            points.append(p)
            ends.append(len(points) - 1)
        pairs.append((ends[0], ends[1], plus - minus))
    return points, pairs


def jacobians(client, objective, remote, at: dict, central: bool = True) -> dict:
    """{integer: (r, J)}: the residuals at ``at[integer]`` and their Jacobian d r / d x (physical
    units) by central (or forward) differences, every point of every integer evaluated on the
    workers at once."""
    plan = {k: _difference_points(objective, x, central) for k, x in at.items()}
    points = [(k, p) for k, (pts, _) in plan.items() for p in pts]
    futures = client.map(
        _evaluate_residuals, [remote] * len(points), [p for _, p in points],
        [k for k, _ in points], pure=False,
    )  # fmt: skip
    rows = client.gather(futures)
    out, i = {}, 0
    for k, (pts, pairs) in plan.items():
        mine = rows[i : i + len(pts)]
        i += len(pts)
        columns = [(mine[hi] - mine[lo]) / step for hi, lo, step in pairs]
        out[k] = (mine[0], np.column_stack(columns) if columns else np.zeros((len(mine[0]), 0)))
    return out


def _damped_step(objective, state: dict, integer) -> bool:
    """One Levenberg-Marquardt step of ``state`` (x, cost, r, J, damping) within the bounds: a
    step that does not lower the cost is retried with 10x the damping. False when none did."""
    lo, hi = np.asarray(objective.lower, dtype=float), np.asarray(objective.upper, dtype=float)
    jac, r = state['J'], state['r']
    jtj, jtr = jac.T @ jac, jac.T @ r
    scale = np.maximum(np.diag(jtj), 1e-300)
    for _attempt in range(6):
        step = np.linalg.solve(jtj + state['damping'] * np.diag(scale), -jtr)
        trial = np.clip(state['x'] + step, lo, hi)
        c = evaluate_cost(objective, trial, integer)
        if c < state['cost']:
            state['relative'] = (state['cost'] - c) / max(state['cost'], 1e-300)
            state['moved'] = float(np.max(np.abs(trial - state['x']) / (hi - lo), initial=0.0))
            state['x'], state['cost'] = trial, c
            state['damping'] = max(state['damping'] / 10.0, 1e-9)
            return True
        state['damping'] *= 10.0
    return False


def levenberg_marquardt(client, objective, remote, starts: dict, iterations: int = 12) -> dict:
    """{integer: (x, cost, r, J)} after at most ``iterations`` damped Gauss-Newton steps from
    each of ``starts`` ({integer: x}), all integers' forward-difference Jacobians computed
    together (the covariance takes a central one: :func:`jacobians`); each stops when
    a step lowers its cost by less than LM_TOLERANCE (relative) or moves less than
    LM_STEP_TOLERANCE."""
    lo, hi = np.asarray(objective.lower, dtype=float), np.asarray(objective.upper, dtype=float)
    states = {k: {'x': np.clip(np.asarray(x, dtype=float), lo, hi)} for k, x in starts.items()}
    moved = {k: s['x'] for k, s in states.items()}
    done = set()
    for _ in range(iterations + 1):
        for k, (r, jac) in jacobians(client, objective, remote, moved, central=False).items():
            states[k].update(r=r, J=jac, cost=float(r @ r))
            states[k].setdefault('damping', 1e-3)
        moved = {}
        for k, state in states.items():
            if k in done:
                continue
            if _damped_step(objective, state, k):
                moved[k] = state['x']
                if state['relative'] < LM_TOLERANCE or state['moved'] < LM_STEP_TOLERANCE:
                    done.add(k)
            else:
                done.add(k)
        if not moved:
            break
    return {k: (s['x'], s['cost'], s['r'], s['J']) for k, s in states.items()}


def best_points(objective, search: Search) -> dict:
    """{integer: (x, cost)}: each CMA-ES run's best point (physical units); the start at an
    infinite cost for a run none of whose points had a finite cost."""
    out = {}
    for k, es in search.strategies.items():
        if es.result.xbest is None:
            out[k] = (np.asarray(objective.start, dtype=float), math.inf)
        else:
            out[k] = (_physical(objective, es.result.xbest), float(es.result.fbest))
    return out

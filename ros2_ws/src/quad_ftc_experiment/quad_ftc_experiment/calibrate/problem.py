"""``calibrate --bag``: the fit of plant parameters to one recorded flight, start to end.

1. the flight and its configuration (calibrate.flight), the components to fit
   (calibrate.parameters);
2. the shooting parameters by CMA-ES, one run per value of the transport delay when it is fitted
   (its profile over the integers), each polished by Levenberg-Marquardt (calibrate.engine); the
   delay with the lowest cost is kept;
3. their uncertainty from the cluster-robust Gauss-Newton covariance (calibrate.uncertainty);
4. the sensor parameters from residual statistics (calibrate.statistics).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quad_ftc_experiment.calibrate import parameters as catalogue
from quad_ftc_experiment.calibrate.flight import Flight
from quad_ftc_experiment.calibrate.shooting import ShootingProblem

SCALE_FLOOR = 1e-9  # a channel's residual scale at least this (a flight the start fits exactly)


class BagObjective:
    """The prediction-error cost of the shooting components (and the delay) on one flight: the
    engine's objective (calibrate.engine)."""

    integer_name = 'command_delay_steps'

    def __init__(self, problem: ShootingProblem, components: list, delay=None):
        self.problem = problem
        self.components = components
        self.delay = delay
        self.lower = [c.lower for c in components]
        self.upper = [c.upper for c in components]
        self.start = [c.start for c in components]
        self.integers = (
            list(range(int(delay.lower), int(delay.upper) + 1)) if delay is not None else [None]
        )

    def values(self, x, integer) -> dict:
        out = catalogue.plant_values(self.components, list(x), self.problem.plant)
        if integer is not None:
            out['command_delay_steps'] = int(integer)
        return out

    def residuals(self, x, integer):
        return self.problem.residuals(self.values(x, integer))

    def cost(self, x, integer) -> float:
        return self.problem.cost(self.values(x, integer))


@dataclass
class Fit:
    """What a fit found (calibrate.outputs writes it)."""

    flight: Flight
    components: list
    objective: BagObjective | None
    values: dict = field(default_factory=dict)  # label -> value (physical units)
    uncertainty: dict = field(default_factory=dict)  # label -> (std, method)
    delay_profile: dict = field(default_factory=dict)  # integer -> cost after its fit
    delay: int | None = None
    cost: float | None = None
    start_cost: float | None = None
    covariance: dict = field(default_factory=dict)
    history: list = field(default_factory=list)
    evaluations: int = 0
    engine: str = ''
    statistics_how: dict = field(default_factory=dict)


def make_problem(flight: Flight, components: list, horizon: int) -> ShootingProblem:
    """The shooting problem of ``flight``: the horizons start from the truth where the bag has
    it, else from the gyro; each residual channel scaled by its RMS at the start values."""
    reference = flight.truth_omega if flight.truth_omega is not None else flight.imu_omega
    problem = ShootingProblem(
        flight.cmd, reference, flight.rotor_thrust, dict(flight.plant), flight.schedule_json,
        flight.control_rate, horizon=horizon, latch_steps=flight.latch_steps,
    )  # fmt: skip
    start = catalogue.plant_values(components, [c.start for c in components], problem.plant)
    for comp in components:
        if comp.method == catalogue.PROFILE:
            start['command_delay_steps'] = int(comp.start)
    pred = problem.predictions(start)
    index = pred['starts'][:, None] + np.arange(1, horizon + 1)[None, :]
    e_omega = pred['omega'] - reference[index]
    problem.omega_scale = max(float(np.sqrt(np.mean(e_omega**2))), SCALE_FLOOR)
    if flight.rotor_thrust is not None:
        e_rot = pred['rotor_thrust'] - flight.rotor_thrust
        problem.thrust_scale_n = max(float(np.sqrt(np.mean(e_rot**2))), SCALE_FLOOR)
    return problem


def split(components: list) -> tuple[list, object, list]:
    """(shooting components, the profiled delay or None, statistics components)."""
    shooting = [c for c in components if c.method == catalogue.SHOOTING]
    profiled = [c for c in components if c.method == catalogue.PROFILE]
    stats = [c for c in components if c.method == catalogue.STATISTICS]
    return shooting, (profiled[0] if profiled else None), stats


def fitted_plant_values(fit: Fit) -> dict:
    """The plant parameters of the fit (PlantParams names), the bag's where not fitted."""
    comps = [c for c in fit.components if c.label in fit.values]
    out = catalogue.plant_values(comps, [fit.values[c.label] for c in comps], fit.flight.plant)
    return out


def shooting_fit(client, fit: Fit, search, out: Path, stream) -> None:
    """Steps 2 and 3 (module docstring) into ``fit``."""
    from quad_ftc_experiment.calibrate import engine, uncertainty

    objective = fit.objective
    if objective.components:
        remote = engine.share(client, objective)
        search = engine.run_generations(client, objective, remote, search, out, stream)
        fit.history, fit.evaluations = search.history, search.evaluations
        starts = {k: x for k, (x, _cost) in engine.best_points(objective, search).items()}
        if stream is not None:
            print(
                f'calibrate: Levenberg-Marquardt from each CMA-ES result ({len(starts)}), '
                'then the covariance',
                file=stream,
                flush=True,
            )
        polished = engine.levenberg_marquardt(client, objective, remote, starts)
    else:  # the delay alone: its cost at each value
        polished = {}
        for integer in objective.integers:
            r, clusters = objective.residuals(np.zeros(0), integer)
            polished[integer] = (np.zeros(0), float(r @ r), r, np.zeros((len(r), 0)))
    fit.delay_profile = {k: v[1] for k, v in polished.items()}
    best = min(polished, key=lambda k: polished[k][1])
    x, fit.cost, r, jac = polished[best]
    if objective.components:  # the covariance from central differences at the fit
        r, jac = engine.jacobians(client, objective, remote, {best: x})[best]
    fit.delay = best
    if fit.objective.delay is not None:
        fit.values[fit.objective.delay.label] = best
        fit.uncertainty[fit.objective.delay.label] = (0.0, 'profile over the integers')
    for comp, value in zip(objective.components, x):
        fit.values[comp.label] = float(value)
    if objective.components:
        _, clusters = objective.residuals(x, best)
        fit.covariance = uncertainty.covariances(r, jac, clusters)
        sd = np.sqrt(np.maximum(np.diag(fit.covariance['sandwich']), 0.0))
        for comp, s in zip(objective.components, sd):
            fit.uncertainty[comp.label] = (float(s), 'sandwich')


def statistics_fit(fit: Fit, stats: list) -> None:
    """Step 4 (module docstring) into ``fit``: with the truth, against it; else against the
    fitted model's one-step prediction and the gyro's rotation."""
    from quad_ftc_experiment.calibrate import statistics

    flight = fit.flight
    if flight.truth_omega is not None:
        found = statistics.with_truth(
            flight.imu_q, flight.imu_omega, flight.truth_q, flight.truth_omega,
            flight.sample_period,
        )  # fmt: skip
    else:
        one_step = ShootingProblem(
            flight.cmd, flight.imu_omega, None, dict(flight.plant), flight.schedule_json,
            flight.control_rate, horizon=1, latch_steps=flight.latch_steps,
        )  # fmt: skip
        omega = one_step.predictions(fitted_plant_values(fit))['omega'][:, 0]
        found = statistics.without_truth(
            flight.imu_q, flight.imu_omega, omega, flight.sample_period
        )
    for comp in stats:
        value, se, how = found[comp.quantity.name]
        pick = (lambda a: float(np.asarray(a)[comp.index])) if comp.quantity.size > 1 else float
        fit.values[comp.label] = pick(value)
        fit.uncertainty[comp.label] = (pick(se), 'statistics')
        fit.statistics_how[comp.quantity.name] = how


def fit_bag(flight: Flight, components: list, options, stream) -> Fit:
    """The whole fit (module docstring). ``options``: seed, workers, scheduler, generations,
    popsize, horizon, out, fresh."""
    from quad_ftc_experiment.calibrate import engine
    from quad_ftc_experiment.sweep.engine import engine as dask_engine

    shooting, delay, stats = split(components)
    problem = make_problem(flight, components, options.horizon)
    fit = Fit(flight, components, BagObjective(problem, shooting, delay))
    if shooting or delay is not None:
        fit.start_cost = fit.objective.cost(
            fit.objective.start, int(delay.start) if delay is not None else None
        )
        key = engine.fingerprint(
            flight.path, [(c.label, c.start, c.lower, c.upper) for c in components],
            options.seed, options.generations, options.popsize, options.horizon,
            flight.uses(),
        )  # fmt: skip
        search = None if options.fresh else engine.load_checkpoint(options.out, key)
        if search is None:
            search = engine.new_search(
                fit.objective, options.seed, key, options.popsize, options.generations
            )
        elif stream is not None:
            print(f'calibrate: resuming at generation {search.generation}', file=stream)
        with dask_engine(options.workers, options.scheduler) as (client, description):
            fit.engine = description
            shooting_fit(client, fit, search, options.out, stream)
    if stats:
        statistics_fit(fit, stats)
    return fit

"""What ``calibrate`` writes into its output directory: ``plant_fit.yaml`` (a plant params overlay,
usable as ``--params-file`` and in a scenario's ``params_files``), ``fit.json`` (value,
uncertainty and its method, bounds, start per parameter; the delay's profile; the costs) and
``report.md`` with its figures (residuals, fitted against recorded signals, convergence)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from quad_ftc_experiment.calibrate import parameters as catalogue

UNCERTAINTY_METHODS = {
    'sandwich': 'standard deviation from the cluster-robust (sandwich) Gauss-Newton covariance of '
    'the prediction-error cost at its minimum, the shooting horizons as clusters',
    'profile over the integers': 'exact: the lowest cost of the profile over the integers '
    '(each value with its own fit; the costs in delay_profile)',
    'statistics': 'standard error of the residual statistic (statistics_methods)',
}
METHODS = {
    catalogue.SHOOTING: 'multiple shooting: prediction error over short horizons from the '
    'recorded states under the recorded commands, minimised by CMA-ES then Levenberg-Marquardt',
    catalogue.PROFILE: 'profile of the shooting cost over the integers (a fit per value)',
    catalogue.STATISTICS: 'residual statistics',
}


def overlay(fit, plant_values: dict) -> dict:
    """The plant params overlay: the fitted parameters only (PlantParams names)."""
    keys = []
    for comp in fit.components:
        if comp.quantity.plant_key not in keys:
            keys.append(comp.quantity.plant_key)
    values = {}
    for key in keys:
        v = plant_values[key]
        values[key] = [float(x) for x in v] if isinstance(v, (list, tuple)) else v
    return {'plant': {'ros__parameters': values}}


def write_overlay(path: Path, fit, plant_values: dict) -> Path:
    import yaml

    head = (
        f'# Plant parameters fitted to {fit.flight.path} by scripts/calibrate.py (fit.json: '
        'values, uncertainties, methods).\n# Overlay on plant.yaml and a profile: --params-file '
        'plant.yaml [--params-file plant_rig.yaml] --params-file plant_fit.yaml\n'
    )
    path.write_text(head + yaml.safe_dump(overlay(fit, plant_values), sort_keys=False))
    return path


def _likelihood_ratios(fit) -> dict:
    """G ln(cost / lowest cost) per delay value, G the number of shooting horizons (report.md
    says what it means)."""
    if not fit.delay_profile:
        return {}
    lowest = min(fit.delay_profile.values())
    horizons = len(fit.objective.problem.starts)
    return {
        str(k): float(horizons * np.log(max(v, 1e-300) / max(lowest, 1e-300)))
        for k, v in fit.delay_profile.items()
    }


def fit_document(fit, plant_values: dict) -> dict:
    """The content of fit.json."""
    params = {}
    for comp in fit.components:
        if comp.label not in fit.values:
            continue
        sd, how = fit.uncertainty.get(comp.label, (None, ''))
        params[comp.label] = {
            'value': fit.values[comp.label],
            'uncertainty': sd,
            'uncertainty_method': UNCERTAINTY_METHODS.get(how, how),
            'method': METHODS[comp.method],
            'unit': comp.quantity.unit,
            'bounds': [comp.lower, comp.upper],
            'start': comp.start,
            'plant_parameter': comp.quantity.plant_key,
        }
    shooting = [c.label for c in (fit.objective.components if fit.objective else [])]
    corr = None
    if fit.covariance:
        from quad_ftc_experiment.calibrate.uncertainty import correlation

        corr = np.round(correlation(fit.covariance['sandwich']), 4).tolist()
    return {
        'bag': fit.flight.path,
        'topics_used': fit.flight.uses(),
        'reference_rate': 'ground_truth/odometry' if fit.flight.truth_omega is not None else 'imu',
        'parameters': params,
        'plant_overlay': overlay(fit, plant_values)['plant']['ros__parameters'],
        'delay_profile': {str(k): v for k, v in fit.delay_profile.items()},
        'delay_likelihood_ratio': _likelihood_ratios(fit),
        'cost': fit.cost,
        'start_cost': fit.start_cost,
        'evaluations': fit.evaluations,
        'generations': len(fit.history),
        'engine': fit.engine,
        'statistics_methods': fit.statistics_how,
        'correlation': {'parameters': shooting, 'matrix': corr},
        'horizon_steps': fit.objective.problem.horizon if fit.objective else None,
    }


def write_outputs(out: Path, fit, plant_values: dict) -> dict:
    """plant_fit.yaml, fit.json and report.md (with figures) in ``out``; returns fit.json's
    content."""
    from quad_ftc_experiment.calibrate import report

    out.mkdir(parents=True, exist_ok=True)
    write_overlay(out / 'plant_fit.yaml', fit, plant_values)
    doc = fit_document(fit, plant_values)
    (out / 'fit.json').write_text(json.dumps(doc, indent=1) + '\n')
    report.write_report(out, fit, doc, plant_values)
    return doc

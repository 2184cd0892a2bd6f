"""The report of a sweep: ``<out>/report.md`` with figures (matplotlib, Agg) and the numbers behind
them.

Pure functions on the table's rows (dicts) and the spec; what each aggregate means is printed in
the report itself:

* **robustness map**: median over onsets and seeds of the max error after the fault, per rotor x
  lambda, one panel per controller, per plant profile;
* **success rate** against lambda, over rotors, onsets and seeds, with 95 % Wilson score intervals
  (:func:`wilson_interval`);
* **difference map** of the compared pair (``report.compare``, default iifc - smc): median over
  paired cases (same profile, fault, onset, seed) of the difference of their max errors;
* **critical effectiveness lambda***: per group of cases that differ only in lambda (one rotor,
  controller, profile, onset, seed), the lowest lambda of the grid down to which every case of the
  group succeeds (:func:`lambda_star`); its spread over the groups of a rotor and controller (min,
  median, max);
* **actuator-model-mismatch map** (specs with ``actuator_model``): median max error per model time
  constant factor x delay offset, per model shape, and the share of paired cases in which the
  model-based controller has the lower max error than each controller without a model.
* **delay margin** (specs with ``link``): per group of cases that differ only in the link's
  delay (one profile, controller, link direction, jitter, loss, fault and seed), the largest
  delay of the grid up to which every case of the group succeeds, walking up from the smallest
  (:func:`delay_margin`); its spread over the groups of a (profile, controller, direction,
  jitter, loss); beside it the transient margin, the same walk with "no divergence and the max
  error below the success limit" (the recovery band left out, so a controller whose steady
  offset fails the band still shows how much delay its loop takes);
* **loss map** (specs with ``link``): success rate and median max error per loss x delay, per
  controller, profile, direction and jitter.

Error rows (the case raised) are counted and listed, never averaged in; diverged cases are results
(their max error counts, they are failures).
"""

from __future__ import annotations

from collections import defaultdict
import math
from pathlib import Path

import numpy as np

from quad_ftc_experiment.analysis.plotting import pyplot
from quad_ftc_experiment.sweep.spec import MODEL_SHAPES, SEVERITY_PATTERNS

Z95 = 1.959963984540054  # two-sided 95 % standard-normal quantile
# (time constant factor, shape, delay offset) of the nominal model: the model = the plant
NOMINAL_MODEL = (1.0, 'up_down', 0)
MODEL_KEYS = ('model_time_constant_factor', 'model_shape', 'model_delay_offset_steps')


# ----- statistics -------------------------------------------------------------------------------
def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion: the p for which
    |k/n - p| <= z sqrt(p (1-p) / n). (nan, nan) for n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def lambda_star(results: dict) -> float | None:
    """The lowest lambda down to which every case succeeds: ``results`` maps lambda -> success (one
    group of cases that differ only in lambda). Walking from the mildest lambda down, lambda* is
    the last one before the first failure; None if the mildest one fails already."""
    star = None
    for lam in sorted(results, reverse=True):
        if not results[lam]:
            break
        star = lam
    return star


def delay_margin(results: dict) -> float | None:
    """The largest delay up to which every case succeeds: ``results`` maps delay -> success (one
    group of cases that differ only in the delay). Walking up from the smallest delay, the margin
    is the last one before the first failure; None if the smallest fails already."""
    margin = None
    for delay in sorted(results):
        if not results[delay]:
            break
        margin = delay
    return margin


def _median(values) -> float:
    v = [x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.median(v)) if v else math.nan


# ----- selections -------------------------------------------------------------------------------
def _usable(rows):
    return [r for r in rows if r['status'] != 'error']


def _uses_model(r) -> bool:
    return r.get('model_time_constant_factor') is not None


def _nominal(rows):
    """Rows of controllers without a model, and of model-based ones only with the nominal model
    (the severity maps compare controllers at their design point; the mismatch map covers the
    rest)."""
    out = []
    for r in rows:
        if not _uses_model(r) or tuple(r[k] for k in MODEL_KEYS) == NOMINAL_MODEL:
            out.append(r)
    return out


def _severity_rows(rows):
    return [r for r in _nominal(_usable(rows)) if r['fault_pattern'] in SEVERITY_PATTERNS]


def _grid_lambdas(rows) -> bool:
    return len({r['fault_lambda'] for r in rows}) <= 25


def _lam_key(rows):
    """lambda as a map axis: the grid's values, or bins of 0.1 for randomly drawn lambdas."""
    if _grid_lambdas(rows):
        return lambda r: r['fault_lambda']
    return lambda r: round(round(r['fault_lambda'] * 10.0) / 10.0, 1)


def _pair_key(r, columns) -> tuple:
    """What two cases of different controllers share when they are the same experiment."""
    skip = {'controller', *MODEL_KEYS}
    return tuple(r.get(c) for c in columns if c not in skip)


# ----- aggregates (the numbers in the report) ---------------------------------------------------
def severity_map(rows, profile: str, controller: str) -> dict:
    """{(rotor, lambda): median max error [deg]} over onsets and seeds."""
    key = _lam_key(rows)
    cells = defaultdict(list)
    for r in rows:
        if r['profile'] == profile and r['controller'] == controller:
            cells[(r['fault_rotor'], key(r))].append(r['max_error_deg'])
    return {k: _median(v) for k, v in cells.items()}


def success_curve(rows, profile: str, controller: str) -> dict:
    """{lambda: (successes, n, wilson_lo, wilson_hi)} over rotors, onsets and seeds."""
    key = _lam_key(rows)
    cells = defaultdict(list)
    for r in rows:
        if r['profile'] == profile and r['controller'] == controller:
            cells[key(r)].append(bool(r['success']))
    out = {}
    for lam, s in sorted(cells.items()):
        k, n = sum(s), len(s)
        out[lam] = (k, n, *wilson_interval(k, n))
    return out


def recovery_curve(rows, profile: str, controller: str) -> dict:
    """{lambda: (median recovery time [s], cases not recovered, n)} over rotors, onsets and
    seeds; a case that is not back inside the band for good by the end has an infinite recovery
    time, which the median keeps (inf when more than half are not)."""
    key = _lam_key(rows)
    cells = defaultdict(list)
    for r in rows:
        if r['profile'] == profile and r['controller'] == controller:
            cells[key(r)].append(float(r['recovery_time_s']))
    return {
        lam: (float(np.median(v)), sum(not math.isfinite(x) for x in v), len(v))
        for lam, v in sorted(cells.items())
    }


def difference_map(rows, profile: str, pair: list, columns: list) -> dict:
    """{(rotor, lambda): median over paired cases of max error (pair[0]) - max error (pair[1])}."""
    key = _lam_key(rows)
    by = {c: {} for c in pair}
    for r in rows:
        if r['profile'] == profile and r['controller'] in by:
            by[r['controller']][_pair_key(r, columns)] = r
    cells = defaultdict(list)
    for k, a in by[pair[0]].items():
        b = by[pair[1]].get(k)
        if b is not None:
            cells[(a['fault_rotor'], key(a))].append(a['max_error_deg'] - b['max_error_deg'])
    return {k: _median(v) for k, v in cells.items()}


def lambda_star_table(rows, columns: list) -> list[dict]:
    """Per (profile, controller, rotor): lambda* of every group (cases differing only in lambda)
    and its spread."""
    groups = defaultdict(dict)
    skip = {'fault_lambda'}
    for r in rows:
        g = tuple(r.get(c) for c in columns if c not in skip)
        groups[g][r['fault_lambda']] = bool(r['success'])
    per = defaultdict(list)
    idx = {c: i for i, c in enumerate(c for c in columns if c not in skip)}
    lam_min = min((r['fault_lambda'] for r in rows), default=math.nan)
    for g, results in groups.items():
        key = (g[idx['profile']], g[idx['controller']], g[idx['fault_rotor']])
        per[key].append(lambda_star(results))
    out = []
    for (profile, ctl, rotor), stars in sorted(per.items()):
        known = [s for s in stars if s is not None]
        out.append(
            {
                'profile': profile,
                'controller': ctl,
                'rotor': rotor,
                'groups': len(stars),
                'fails_at_mildest': len(stars) - len(known),
                'lambda_min_grid': lam_min,
                'min': min(known) if known else None,
                'median': _median(known) if known else None,
                'max': max(known) if known else None,
            }
        )
    return out


LINK_GROUP = ('link_direction', 'link_jitter_s', 'link_loss', 'link_loss_model')


def _spread(values: list) -> dict:
    known = [v for v in values if v is not None]
    return {
        'min': min(known) if known else None,
        'median': _median(known) if known else None,
        'max': max(known) if known else None,
        'fails_at_smallest': len(values) - len(known),
    }


def transient_ok(row: dict, max_error_deg: float) -> bool:
    """No divergence and the max error after the fault below ``max_error_deg`` (the success
    criterion without its recovery band)."""
    return row['status'] == 'ok' and row['max_error_deg'] < max_error_deg


def delay_margin_table(rows, columns: list, max_error_deg: float) -> list[dict]:
    """Per (profile, controller, link direction, jitter, loss, loss model): the delay margin
    (:func:`delay_margin` of success) of every group of cases that differ only in the delay, and
    the transient margin (of :func:`transient_ok`), each with its spread over the groups."""
    group_columns = [c for c in columns if c != 'link_delay_s']
    groups = defaultdict(lambda: ({}, {}))
    for r in rows:
        success, transient = groups[tuple(r.get(c) for c in group_columns)]
        success[r['link_delay_s']] = bool(r['success'])
        transient[r['link_delay_s']] = transient_ok(r, max_error_deg)
    per = defaultdict(list)
    for g, (success, transient) in groups.items():
        named = dict(zip(group_columns, g))
        key = (named['profile'], named['controller'], *(named[c] for c in LINK_GROUP))
        per[key].append((delay_margin(success), delay_margin(transient), min(success)))
    out = []
    for key, margins in sorted(per.items()):
        entry = dict(zip(('profile', 'controller', *LINK_GROUP), key))
        entry.update(
            groups=len(margins),
            smallest_delay_s=min(m[2] for m in margins),
            margin=_spread([m[0] for m in margins]),
            transient=_spread([m[1] for m in margins]),
        )
        out.append(entry)
    return out


def loss_map(rows, profile: str, controller: str, direction: str, jitter: float) -> dict:
    """{(loss, delay): (successes, n, median max error [deg])} over the faults and seeds of one
    controller, profile, link direction and jitter (every loss model pooled)."""
    cells = defaultdict(list)
    for r in rows:
        if (r['profile'], r['controller'], r['link_direction'], r['link_jitter_s']) == (
            profile,
            controller,
            direction,
            jitter,
        ):
            cells[(r['link_loss'], r['link_delay_s'])].append(r)
    return {
        k: (sum(bool(r['success']) for r in v), len(v), _median(r['max_error_deg'] for r in v))
        for k, v in sorted(cells.items())
    }


def mismatch_table(rows, columns: list) -> list[dict]:
    """Per (profile, model controller, shape, delay offset, factor): median max error, success
    count, and per reference controller (one without a model) the share of paired cases won (lower
    max error)."""
    usable = _usable(rows)
    refs = sorted({r['controller'] for r in usable if not _uses_model(r)})
    ref_rows = {
        c: {(r['profile'], _pair_key(r, columns)): r for r in usable if r['controller'] == c}
        for c in refs
    }
    cells = defaultdict(list)
    for r in usable:
        if _uses_model(r):
            cells[
                (
                    r['profile'],
                    r['controller'],
                    r['model_shape'],
                    r['model_delay_offset_steps'],
                    r['model_time_constant_factor'],
                )
            ].append(r)
    out = []
    for (profile, ctl, shape, offset, factor), rs in sorted(cells.items()):
        entry = {
            'profile': profile,
            'controller': ctl,
            'shape': shape,
            'delay_offset': offset,
            'factor': factor,
            'n': len(rs),
            'median_max_error_deg': _median(r['max_error_deg'] for r in rs),
            'successes': sum(bool(r['success']) for r in rs),
            'wins': {},
        }
        for c in refs:
            pairs = [(r, ref_rows[c].get((profile, _pair_key(r, columns)))) for r in rs]
            pairs = [(a, b) for a, b in pairs if b is not None]
            entry['wins'][c] = (
                sum(a['max_error_deg'] < b['max_error_deg'] for a, b in pairs),
                len(pairs),
            )
        out.append(entry)
    return out


def reference_summary(rows) -> list[dict]:
    """Per (profile, controller without a model): median max error and success count (the mismatch
    map's references)."""
    cells = defaultdict(list)
    for r in _usable(rows):
        if not _uses_model(r):
            cells[(r['profile'], r['controller'])].append(r)
    return [
        {
            'profile': p,
            'controller': c,
            'n': len(rs),
            'median_max_error_deg': _median(r['max_error_deg'] for r in rs),
            'successes': sum(bool(r['success']) for r in rs),
        }
        for (p, c), rs in sorted(cells.items())
    ]


def beats_ranges(table: list[dict], reference: str) -> list[str]:
    """Lines saying, per (controller, shape, delay offset), over which factors the model controller
    has the lower max error in every paired case against ``reference``."""
    lines = []
    by = defaultdict(list)
    for e in table:
        if reference in e['wins']:
            by[(e['profile'], e['controller'], e['shape'], e['delay_offset'])].append(e)
    for (profile, ctl, shape, offset), es in sorted(by.items()):
        won = [
            e['factor']
            for e in es
            if e['wins'][reference][1] and e['wins'][reference][0] == e['wins'][reference][1]
        ]
        allf = [e['factor'] for e in es]
        plural = 's' if len(won) != 1 else ''
        won_text = ', '.join(f'{f:g}' for f in won) or 'none'
        lines.append(
            f'{profile}, {ctl}, model shape {shape}, delay offset {offset:+d}: beats '
            f'{reference} in every pair at factor{plural} {won_text} '
            f'(of {", ".join(f"{f:g}" for f in allf)})'
        )
    return lines


# ----- figures ----------------------------------------------------------------------------------
def _heatmap(ax, cells: dict, rows_axis: list, cols_axis: list, norm, cmap, fmt='{:.2g}'):
    data = np.full((len(rows_axis), len(cols_axis)), np.nan)
    for (a, b), v in cells.items():
        if a in rows_axis and b in cols_axis:
            data[rows_axis.index(a), cols_axis.index(b)] = v
    im = ax.imshow(data, origin='lower', aspect='auto', cmap=cmap, norm=norm)
    ax.set_xticks(
        range(len(cols_axis)),
        [f'{c:g}' if isinstance(c, float) else str(c) for c in cols_axis],
        fontsize=7,
    )
    ax.set_yticks(range(len(rows_axis)), [str(r) for r in rows_axis], fontsize=8)
    for i in range(len(rows_axis)):
        for j in range(len(cols_axis)):
            if np.isfinite(data[i, j]):
                ax.text(
                    j,
                    i,
                    fmt.format(data[i, j]),
                    ha='center',
                    va='center',
                    fontsize=6,
                    color='k',
                    bbox={'boxstyle': 'square,pad=0.05', 'fc': 'w', 'ec': 'none', 'alpha': 0.55},
                )
    return im


def _positive_range(values):
    v = [x for x in values if np.isfinite(x) and x > 0]
    if not v:
        return 1e-3, 1.0
    return max(min(v), 1e-4), max(max(v), min(v) * 10)


def figure_severity_maps(rows, profile, controllers, out: Path) -> str:
    from matplotlib.colors import LogNorm

    plt = pyplot()
    maps = {c: severity_map(rows, profile, c) for c in controllers}
    rotors = sorted({k[0] for m in maps.values() for k in m})
    lams = sorted({k[1] for m in maps.values() for k in m})
    lo, hi = _positive_range([v for m in maps.values() for v in m.values()])
    fig, axes = plt.subplots(
        1, len(controllers), figsize=(4.6 * len(controllers), 2.9), squeeze=False
    )
    norm = LogNorm(vmin=lo, vmax=hi)
    for ax, c in zip(axes[0], controllers):
        im = _heatmap(
            ax, {k: max(v, lo) for k, v in maps[c].items()}, rotors, lams, norm, 'viridis'
        )
        ax.set_title(f'{c}: max error after the fault [deg]', fontsize=9)
        ax.set_xlabel('lambda (effectiveness left)', fontsize=8)
        ax.set_ylabel('rotor', fontsize=8)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.9)
    fig.suptitle(f'profile {profile}: median over onsets and seeds', fontsize=9, y=1.04)
    name = f'fig_max_error_{profile}.png'
    fig.savefig(out / name, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return name


def figure_success(rows, profile, controllers, out: Path) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 3.2))
    for c in controllers:
        curve = success_curve(rows, profile, c)
        lams = list(curve)
        rate = [curve[x][0] / curve[x][1] for x in lams]
        n = curve[lams[0]][1] if lams else 0
        ax.plot(lams, rate, marker='o', ms=3, label=f'{c} (n = {n} per lambda)')
        ax.fill_between(lams, [curve[x][2] for x in lams], [curve[x][3] for x in lams], alpha=0.2)
    ax.set_xlabel('lambda (effectiveness left)')
    ax.set_ylabel('success rate')
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(
        f'profile {profile}: success rate, 95 % Wilson interval (over rotors, onsets, seeds)',
        fontsize=8,
    )
    name = f'fig_success_{profile}.png'
    fig.savefig(out / name, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return name


def figure_difference(rows, profile, pair, columns, out: Path) -> str:
    from matplotlib.colors import SymLogNorm

    plt = pyplot()
    cells = difference_map(rows, profile, pair, columns)
    rotors = sorted({k[0] for k in cells})
    lams = sorted({k[1] for k in cells})
    vmax = max([abs(v) for v in cells.values() if np.isfinite(v)] or [1.0])
    fig, ax = plt.subplots(figsize=(6.0, 2.9))
    im = _heatmap(
        ax,
        cells,
        rotors,
        lams,
        SymLogNorm(linthresh=0.01, vmin=-vmax, vmax=vmax),
        'RdBu_r',
        '{:+.2g}',
    )
    fig.colorbar(im, ax=ax)
    ax.set_xlabel('lambda (effectiveness left)', fontsize=8)
    ax.set_ylabel('rotor', fontsize=8)
    ax.set_title(
        f'profile {profile}: max error {pair[0]} - {pair[1]} [deg], median over paired '
        f'cases (blue: {pair[0]} lower)',
        fontsize=8,
    )
    name = f'fig_difference_{profile}.png'
    fig.savefig(out / name, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return name


def figure_lambda_star(table, out: Path) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    keys = sorted({(e['profile'], e['controller']) for e in table})
    width = 0.8 / max(1, len(keys))
    for i, (profile, ctl) in enumerate(keys):
        es = [
            e
            for e in table
            if (e['profile'], e['controller']) == (profile, ctl) and e['median'] is not None
        ]
        x = [e['rotor'] - 0.4 + width * (i + 0.5) for e in es]
        med = [e['median'] for e in es]
        err = [[m - e['min'] for m, e in zip(med, es)], [e['max'] - m for m, e in zip(med, es)]]
        ax.errorbar(x, med, yerr=err, fmt='o', ms=4, capsize=3, label=f'{ctl} [{profile}]')
    ax.set_xticks([1, 2, 3, 4])
    ax.set_xlabel('rotor')
    ax.set_ylabel('lambda* (median, min..max)')
    ax.set_ylim(0.0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(
        'critical effectiveness: lowest lambda down to which every case succeeds', fontsize=8
    )
    name = 'fig_lambda_star.png'
    fig.savefig(out / name, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return name


def figure_loss_map(rows, profile: str, direction: str, jitter: float, ctls, out: Path) -> str:
    """Success rate over loss x delay, one panel per controller."""
    plt = pyplot()
    maps = {c: loss_map(rows, profile, c, direction, jitter) for c in ctls}
    losses = sorted({k[0] for m in maps.values() for k in m})
    delays = sorted({k[1] for m in maps.values() for k in m})
    ncols = min(3, len(ctls))
    nrows = -(-len(ctls) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 2.6 * nrows), squeeze=False)
    im = None
    for ax, c in zip(axes.flat, ctls):
        cells = {(loss, d * 1e3): v[0] / v[1] for (loss, d), v in maps[c].items() if v[1]}
        im = _heatmap(ax, cells, losses, [d * 1e3 for d in delays], None, 'RdYlGn', '{:.2f}')
        im.set_clim(0.0, 1.0)
        ax.set_title(f'{c}: success rate', fontsize=9)
        ax.set_xlabel('one-way delay [ms]', fontsize=8)
        ax.set_ylabel('loss', fontsize=8)
    for ax in list(axes.flat)[len(ctls) :]:
        ax.set_visible(False)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.9)
    fig.suptitle(
        f'profile {profile}, link {direction}, jitter {jitter * 1e3:g} ms: success rate over '
        'faults and seeds',
        fontsize=9,
        y=1.02,
    )
    name = f'fig_loss_map_{profile}_{direction}_jitter{jitter * 1e3:g}ms.png'
    fig.savefig(out / name, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return name


def figure_mismatch(table, references, out: Path) -> list[str]:
    from matplotlib.colors import LogNorm

    plt = pyplot()
    names = []
    for profile, ctl in sorted({(e['profile'], e['controller']) for e in table}):
        es = [e for e in table if (e['profile'], e['controller']) == (profile, ctl)]
        shapes = [x for x in MODEL_SHAPES if any(e['shape'] == x for e in es)]
        factors = sorted({e['factor'] for e in es})
        offsets = sorted({e['delay_offset'] for e in es})
        refs = sorted({c for e in es for c in e['wins']})
        ncols = len(shapes)
        fig, axes = plt.subplots(
            1 + len(refs), ncols, figsize=(4.4 * ncols, 2.5 * (1 + len(refs))), squeeze=False
        )
        lo, hi = _positive_range([e['median_max_error_deg'] for e in es])
        ref_text = '; '.join(
            f'{r["controller"]}: {r["median_max_error_deg"]:.3g} deg'
            for r in references
            if r['profile'] == profile
        )
        for j, shape in enumerate(shapes):
            cells = {
                (e['delay_offset'], e['factor']): max(e['median_max_error_deg'], lo)
                for e in es
                if e['shape'] == shape
            }
            im = _heatmap(
                axes[0, j], cells, offsets, factors, LogNorm(vmin=lo, vmax=hi), 'viridis'
            )
            axes[0, j].set_title(f'{ctl}, model {shape}: median max error [deg]', fontsize=8)
            axes[0, j].set_ylabel('delay offset [steps]', fontsize=8)
            fig.colorbar(im, ax=axes[0, j])
            for i, ref in enumerate(refs, start=1):
                wins = {
                    (e['delay_offset'], e['factor']): (
                        e['wins'][ref][0] / e['wins'][ref][1] if e['wins'][ref][1] else math.nan
                    )
                    for e in es
                    if e['shape'] == shape
                }
                im2 = _heatmap(axes[i, j], wins, offsets, factors, None, 'RdYlGn', '{:.2f}')
                im2.set_clim(0.0, 1.0)
                axes[i, j].set_title(f'share of pairs with lower max error than {ref}', fontsize=8)
                axes[i, j].set_ylabel('delay offset [steps]', fontsize=8)
                fig.colorbar(im2, ax=axes[i, j])
            axes[-1, j].set_xlabel('model time constant / plant time constant', fontsize=8)
        fig.suptitle(
            f'profile {profile}: actuator model of {ctl} against the plant (references, '
            f'median max error: {ref_text})',
            fontsize=8,
        )
        name = f'fig_mismatch_{profile}_{ctl}.png'
        fig.savefig(out / name, dpi=110, bbox_inches='tight')
        plt.close(fig)
        names.append(name)
    return names


# ----- the report -------------------------------------------------------------------------------
def _fmt(x, spec='.3g') -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return 'n/a'
    if isinstance(x, float) and math.isinf(x):
        return 'inf'
    return format(x, spec)


def _table_row(cells) -> str:
    """A markdown table row of already formatted cells."""
    return '| ' + ' | '.join(str(c) for c in cells) + ' |'


def _header_lines(spec, rows: list[dict], meta: dict | None) -> list[str]:
    """Title, spec, case counts, the success criterion and the seed note."""
    engine = (
        f', engine: {meta["engine"]}, {meta["wall_s"]:g} s wall, code {meta["code_version"]}'
        if meta
        else ''
    )
    lines = [
        f'# Sweep `{spec.name}`',
        '',
        spec.description,
        '',
        f'Spec: `{spec.path}`; {len(rows)} cases' + engine + '.',
        '',
    ]
    status = {s: sum(r['status'] == s for r in rows) for s in ('ok', 'diverged', 'error')}
    lines += [
        f'Status: {status["ok"]} ok, {status["diverged"]} diverged, {status["error"]} '
        f'errors (error rows are left out of every aggregate below).',
        '',
    ]
    sc = spec.success
    lines += [
        '**Success** (per case): status ok (the error angle stays below '
        f'{sc["divergence_deg"]:g} deg and the state finite), the max error angle after the '
        f'first fault below {sc["max_error_deg"]:g} deg, and the error back inside '
        f'{sc["recovery_band_deg"]:g} deg, for good, within {sc["recovery_within_s"]:g} s '
        'of the last fault. Errors are of the ground truth: e = q_d^-1 (x) q_true, angle '
        '2 acos|e0|.',
        '',
    ]
    seedless = sorted({r['profile'] for r in rows if r['seed_dependent'] is False})
    if seedless and spec.link is None:
        lines += [
            f'Seeds: the profile(s) {", ".join(seedless)} have no noise, so every seed '
            'flies the same flight; their cases were flown once (seed column = the first '
            'seed), and their success rates count rotors and onsets only.',
            '',
        ]
    elif seedless:
        lines += [
            f'Seeds: the profile(s) {", ".join(seedless)} have no noise, so over a link '
            'without jitter or loss every seed flies the same flight: those cases were flown '
            'once (seed column = the first seed, `seed_dependent` false); with jitter or loss '
            'the link draws from the seed, and every seed was flown.',
            '',
        ]
    return lines


MAX_ERRORS_LISTED = 20


def _error_lines(rows: list[dict]) -> list[str]:
    """The cases that raised (the first MAX_ERRORS_LISTED), with their messages."""
    errors = [r for r in rows if r['status'] == 'error']
    if not errors:
        return []
    lines = ['## Errors', '', '| case | profile | controller | message |', '|---|---|---|---|']
    for r in errors[:MAX_ERRORS_LISTED]:
        lines.append(_table_row([r['case_id'], r['profile'], r['controller'], r['message'][:200]]))
    lines += [f'({len(errors)} in all)' if len(errors) > MAX_ERRORS_LISTED else '', '']
    return lines


def _severity_table_lines(sev, profile: str, ctls: list, lams: list) -> list[str]:
    """Median max error per controller, rotor and lambda."""
    lines = [
        '| controller | rotor | ' + ' | '.join(f'{x:g}' for x in lams) + ' |',
        '|---|---|' + '---|' * len(lams),
    ]
    for c in ctls:
        m = severity_map(sev, profile, c)
        for rotor in sorted({k[0] for k in m}):
            lines.append(_table_row([c, rotor, *(_fmt(m.get((rotor, x))) for x in lams)]))
    return lines


def _per_lambda_table_lines(ctls: list, lams: list, curve_of, cell) -> list[str]:
    """A row per controller, a column per lambda: ``cell(curve_of(c)[lambda])``, 'n/a' where the
    curve has no such lambda."""
    lines = [
        '| controller | ' + ' | '.join(f'{x:g}' for x in lams) + ' |',
        '|---|' + '---|' * len(lams),
    ]
    for c in ctls:
        curve = curve_of(c)
        lines.append(_table_row([c, *(cell(curve[x]) if x in curve else 'n/a' for x in lams)]))
    return lines


def _success_table_lines(sev, profile: str, ctls: list, lams: list) -> list[str]:
    """Successes / cases and the Wilson interval per controller and lambda."""

    def cell(point):
        k, n, lo, hi = point
        return f'{k}/{n} [{lo:.2f}, {hi:.2f}]'

    return _per_lambda_table_lines(ctls, lams, lambda c: success_curve(sev, profile, c), cell)


def _recovery_table_lines(sev, profile: str, ctls: list, lams: list) -> list[str]:
    """Median recovery time and the count not recovered per controller and lambda."""

    def cell(point):
        median, never, n = point
        return f'{_fmt(median)}' + (f' ({never}/{n} never)' if never else '')

    return _per_lambda_table_lines(ctls, lams, lambda c: recovery_curve(sev, profile, c), cell)


def _profile_lines(spec, sev, profile: str, columns: list, out: Path) -> list[str]:
    """One profile's robustness map, success rates and (for the compared pair) difference map."""
    ctls = [
        c
        for c in spec.controllers
        if any(r['profile'] == profile and r['controller'] == c for r in sev)
    ]
    lines = [
        f'### Profile `{profile}`',
        '',
        f'![max error]({figure_severity_maps(sev, profile, ctls, out)})',
        '',
    ]
    lams = sorted({_lam_key(sev)(r) for r in sev if r['profile'] == profile})
    lines += _severity_table_lines(sev, profile, ctls, lams)
    lines += [
        '',
        f'![success]({figure_success(sev, profile, ctls, out)})',
        '',
        'Success rate per lambda (successes / cases, 95 % Wilson interval):',
        '',
    ]
    lines += _success_table_lines(sev, profile, ctls, lams)
    lines += [
        '',
        'Recovery time [s]: from the last fault until the error is back inside the recovery '
        'band for good, median over rotors, onsets and seeds ("inf": more than half never '
        'back by the end; in brackets the cases never back):',
        '',
    ]
    lines += _recovery_table_lines(sev, profile, ctls, lams)
    lines.append('')
    if spec.compare and all(c in ctls for c in spec.compare):
        a, b = spec.compare
        lines += [
            f'![difference]({figure_difference(sev, profile, spec.compare, columns, out)})',
            '',
            f'Max error {a} - {b} [deg], median over paired cases (same fault, onset '
            f'and seed): negative where {a} is better.',
            '',
        ]
    return lines


def _robustness_lines(spec, sev, columns: list, out: Path) -> list[str]:
    """The robustness maps of every profile (severity patterns, nominal model)."""
    lines = [
        '## Robustness maps',
        '',
        'Max error angle after the fault [deg], median over onsets and seeds; model-based '
        "controllers at the nominal model (the plant's lag and delay) where the spec varies "
        'the model.',
        '',
    ]
    for profile in sorted({r['profile'] for r in sev}):
        lines += _profile_lines(spec, sev, profile, columns, out)
    return lines


def _lambda_star_lines(sev, columns: list, out: Path) -> list[str]:
    """lambda* per profile, controller and rotor (on a lambda grid only)."""
    if not _grid_lambdas(sev):
        return [
            '(lambda drawn at random: lambda* is defined on a grid and not computed; the maps '
            'bin lambda to 0.1.)',
            '',
        ]
    table = lambda_star_table(sev, columns)
    lines = [
        '## Critical effectiveness lambda*',
        '',
        'For each group of cases that differ only in lambda (one profile, controller, rotor, '
        'onset and seed), lambda* is the lowest lambda of the grid down to which every case '
        'of the group succeeds, walking down from the mildest fault (1.0 = fails at the '
        "first fault below 1 on the grid; the grid's lowest value = no failure on the "
        'grid). Spread: min, median and max over the groups; "fails at mildest" counts '
        'groups whose mildest case already fails.',
        '',
        f'![lambda*]({figure_lambda_star(table, out)})',
        '',
        '| profile | controller | rotor | groups | lambda* min | median | max | '
        'fails at mildest |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for e in table:
        lines.append(
            _table_row(
                [
                    e['profile'],
                    e['controller'],
                    e['rotor'],
                    e['groups'],
                    _fmt(e['min']),
                    _fmt(e['median']),
                    _fmt(e['max']),
                    e['fails_at_mildest'],
                ]
            )
        )
    lines.append('')
    return lines


def _mismatch_table_lines(table: list[dict], ref_names: list) -> list[str]:
    """Per model (shape, delay offset, factor): median max error, successes, wins per reference."""
    lines = [
        '| profile | controller | shape | delay offset | factor | median max error [deg] | '
        'successes | ' + ' | '.join(f'wins vs {c}' for c in ref_names) + ' |',
        '|---|---|---|---|---|---|---|' + '---|' * len(ref_names),
    ]
    for e in table:
        lines.append(
            _table_row(
                [
                    e['profile'],
                    e['controller'],
                    e['shape'],
                    f'{e["delay_offset"]:+d}',
                    f'{e["factor"]:g}',
                    _fmt(e['median_max_error_deg']),
                    f'{e["successes"]}/{e["n"]}',
                    *(f'{e["wins"][c][0]}/{e["wins"][c][1]}' for c in ref_names),
                ]
            )
        )
    return lines


def _mismatch_lines(rows: list[dict], columns: list, out: Path) -> list[str]:
    """The actuator-model mismatch section: figures, the references and the model table."""
    table = mismatch_table(rows, columns)
    refs = reference_summary(rows)
    lines = [
        '## Actuator-model mismatch',
        '',
        "The model-based controller's actuator model against the plant: its lag is `factor` "
        "times the plant's (spin-down scaled with it for `up_down`, equal to the model's "
        "spin-up for `symmetric`), its delay the plant's plus `delay offset` control "
        'periods. Median max error over faults and seeds; "wins" = paired cases (same fault, '
        'seed) in which it has the lower max error than the reference controller (which has '
        'no model).',
        '',
    ]
    for name in figure_mismatch(table, refs, out):
        lines += [f'![mismatch]({name})', '']
    lines += [
        'References (no actuator model):',
        '',
        '| profile | controller | cases | median max error [deg] | successes |',
        '|---|---|---|---|---|',
    ]
    for r in refs:
        lines.append(
            _table_row(
                [
                    r['profile'],
                    r['controller'],
                    r['n'],
                    _fmt(r['median_max_error_deg']),
                    f'{r["successes"]}/{r["n"]}',
                ]
            )
        )
    ref_names = sorted({c for e in table for c in e['wins']})
    lines.append('')
    lines += _mismatch_table_lines(table, ref_names)
    lines.append('')
    for ref in ref_names:
        lines += [
            f'Where the model-based controller beats `{ref}` (lower max error in every '
            'paired case):',
            '',
        ]
        lines += [f'- {x}' for x in beats_ranges(table, ref)]
        lines.append('')
    return lines


def _ms(x) -> str:
    return 'n/a' if x is None else f'{x * 1e3:g}'


def _margin_lines(table: list[dict]) -> list[str]:
    lines = [
        '| profile | controller | direction | jitter [ms] | loss | groups | delay margin [ms] '
        'min | median | max | fails at smallest | transient margin [ms] min | median | max |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for e in table:
        m, t = e['margin'], e['transient']
        loss = f'{e["link_loss"]:g}' + (
            f' ({e["link_loss_model"]})' if e['link_loss_model'] != 'none' else ''
        )
        lines.append(
            _table_row(
                [
                    e['profile'],
                    e['controller'],
                    e['link_direction'],
                    f'{e["link_jitter_s"] * 1e3:g}',
                    loss,
                    e['groups'],
                    _ms(m['min']),
                    _ms(m['median']),
                    _ms(m['max']),
                    m['fails_at_smallest'],
                    _ms(t['min']),
                    _ms(t['median']),
                    _ms(t['max']),
                ]
            )
        )
    return lines


def _worst(spread: dict) -> str:
    """The smallest margin of the groups [ms], 'none' if a group has none."""
    return 'none' if spread['fails_at_smallest'] else _ms(spread['min'])


def _margin_summary_lines(table: list[dict], ctls: list) -> list[str]:
    """Each controller's delay margin (and transient margin) per profile and direction: the min
    over the groups, with the link's other impairments at their smallest values of the grid."""
    if not table:
        return []
    jitter = min(e['link_jitter_s'] for e in table)
    loss = min(e['link_loss'] for e in table)
    picked = {
        (e['profile'], e['link_direction'], e['controller']): e
        for e in table
        if e['link_jitter_s'] == jitter and e['link_loss'] == loss
    }
    columns = sorted({(p, d) for p, d, _ in picked})
    lines = [
        f"Each controller's delay margin / transient margin [ms] (the min over its groups) at "
        f'jitter {jitter * 1e3:g} ms and loss {loss:g}; "none": it fails at the smallest delay '
        "already. A margin m below the grid's largest delay means a failure at the next delay: "
        'the margin lies between m and that delay.',
        '',
        '| controller | ' + ' | '.join(f'{p}, {d}' for p, d in columns) + ' |',
        '|---|' + '---|' * len(columns),
    ]
    for c in ctls:
        cells = []
        for p, d in columns:
            e = picked.get((p, d, c))
            cells.append('' if e is None else f'{_worst(e["margin"])} / {_worst(e["transient"])}')
        lines.append(_table_row([c, *cells]))
    return lines + ['']


def _loss_map_table(rows, profile: str, direction: str, jitter: float, ctls) -> list[str]:
    delays = sorted({r['link_delay_s'] for r in rows})
    lines = [
        '| controller | loss | ' + ' | '.join(_ms(d) for d in delays) + ' |',
        '|---|---|' + '---|' * len(delays),
    ]
    for c in ctls:
        cells = loss_map(rows, profile, c, direction, jitter)
        for loss in sorted({k[0] for k in cells}):
            lines.append(
                _table_row(
                    [
                        c,
                        f'{loss:g}',
                        *(
                            f'{cells[(loss, d)][0]}/{cells[(loss, d)][1]}, '
                            f'{_fmt(cells[(loss, d)][2])}'
                            if (loss, d) in cells
                            else ''
                            for d in delays
                        ),
                    ]
                )
            )
    return lines


def _link_lines(spec, rows: list[dict], columns: list, out: Path) -> list[str]:
    """The link sections: every controller's delay margin, and the loss maps."""
    usable = _nominal(_usable(rows))
    table = delay_margin_table(usable, columns, spec.success['max_error_deg'])
    ctl_names = {e['controller'] for e in table}
    lines = [
        '## Link: delay margin',
        '',
        'The link sits between the plant and the controller (quad_ftc_common.link in sim '
        'time; the command answering a sample acts from the first control deadline after it '
        'is back: a round trip d acts ceil(d / T) control periods late). Delays are one-way, '
        'per impaired direction (`both`: the round trip is twice it). For each group of cases '
        'that differ only in the delay (one profile, controller, direction, jitter, loss, '
        'fault and seed), the **delay margin** is the largest delay of the grid up to which '
        'every case of the group succeeds, walking up from the smallest delay of the group '
        '(0, or the smallest the jitter allows); "fails at smallest" counts groups whose '
        'smallest delay fails already (no margin). The **transient margin** is the same walk '
        f'with "not diverged and max error below {spec.success["max_error_deg"]:g} deg" (the '
        'recovery band left out). Spread: min, median and max over the groups; the '
        "controller's margin is the min.",
        '',
    ]
    lines += _margin_summary_lines(table, [c for c in spec.controllers if c in ctl_names])
    lines += _margin_lines(table)
    lines += [
        '',
        '## Link: loss map',
        '',
        'Per loss (rows) and one-way delay [ms] (columns): successes / cases and the median '
        'max error after the fault [deg], over faults and seeds.',
        '',
    ]
    for profile in sorted({r['profile'] for r in usable}):
        sub = [r for r in usable if r['profile'] == profile]
        ctls = [c for c in spec.controllers if any(r['controller'] == c for r in sub)]
        for direction, jitter in sorted({(r['link_direction'], r['link_jitter_s']) for r in sub}):
            name = figure_loss_map(sub, profile, direction, jitter, ctls, out)
            lines += [
                f'### Profile `{profile}`, link `{direction}`, jitter {jitter * 1e3:g} ms',
                '',
                f'![loss map]({name})',
                '',
            ]
            lines += _loss_map_table(sub, profile, direction, jitter, ctls)
            lines.append('')
    return lines


def unimpaired(rows: list[dict]) -> list[dict]:
    """The rows of a link sweep flown over a link with no delay, jitter or loss (the lockstep
    flight: the severity maps' rows)."""
    return [
        r
        for r in rows
        if r['link_delay_s'] == 0 and r['link_jitter_s'] == 0 and r['link_loss'] == 0
    ]


FILES_LINES = [
    '## Files',
    '',
    '`cases.csv` (the journal, one row per case as it finished), `cases.parquet` (the '
    'same, typed), `spec.yaml` (the spec as run), `sweep.json` (counts, engine, wall '
    'time).',
    '',
]


def write_report(spec, rows: list[dict], out: Path, meta: dict | None = None) -> Path:
    """``out/report.md`` and its figures; returns the report's path."""
    out = Path(out)
    columns = list(spec.columns)
    lines = _header_lines(spec, rows, meta) + _error_lines(rows)
    link = spec.link is not None
    sev = _severity_rows(unimpaired(rows) if link else rows)
    if sev and link:
        lines += [
            '(The robustness maps and lambda* below are of the cases with an unimpaired link: '
            'no delay, jitter or loss; the link sections follow them.)',
            '',
        ]
    if sev:
        lines += _robustness_lines(spec, sev, columns, out)
        lines += _lambda_star_lines(sev, columns, out)
    if spec.actuator_model is not None:
        lines += _mismatch_lines(rows, columns, out)
    if link:
        lines += _link_lines(spec, rows, columns, out)
    lines += FILES_LINES
    path = out / 'report.md'
    path.write_text('\n'.join(lines))
    return path

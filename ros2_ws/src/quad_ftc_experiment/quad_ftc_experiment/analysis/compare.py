"""Are two recordings the same flight? ``scripts/compare_runs.py A B`` (``ros2 run
quad_ftc_experiment compare``): A and B are bags or launcher output directories (every
``<variant>/<controller>/bag`` of A is compared with the same path in B).

Every decoded topic (quad_ftc_experiment.bags.cdr.DECODED_TOPICS) is compared stamp for stamp and
value for value (exact, NaN equal to NaN), on the unique header stamps: a re-sent sample (a
lockstep plant's re-send, recorded again, e.g. after a loss on a link) counts once, and each
repetition must carry its first message's values exactly, or the run differs. With ``--prefix`` the
stamps of A only need to be a leading part of B's: a shorter run against a longer one of the same
scenario (a lockstep flight does not depend on how long it goes on). ``fault/lambda`` and
``fault/state`` are skipped unless ``--faults``: they are the injector's schedule sampled at its
publishing rate, not the flight (the plant applies the schedule itself).
Exit code 0: identical; 1: a difference (printed); 2: bad input.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
import sys

import numpy as np

FAULT_TOPICS = ('fault/lambda', 'fault/state')


@dataclass
class TopicComparison:
    run: str
    topic: str
    stamps: tuple[int, int]  # unique stamps in A, in B
    identical: bool
    detail: str = ''


def bag_pairs(a: Path, b: Path) -> list[tuple[str, Path, Path]]:
    """``(name, bag_a, bag_b)``: the two bags themselves, or every run bag of directory ``a`` with
    the same relative path under ``b``."""
    if (a / 'metadata.yaml').exists():
        return [(a.name, a, b)]
    bags = sorted(p.parent for p in a.glob('**/bag/metadata.yaml'))
    if not bags:
        raise ValueError(f'{a}: neither a bag nor a directory with run bags')
    return [(str(p.parent.relative_to(a)), p, b / p.relative_to(a)) for p in bags]


def _unique(series):
    stamps, first = np.unique(series.ns, return_index=True)
    return stamps, first


def _same(va, vb) -> np.ndarray:
    """Row by row: equal values (NaN equal to NaN)."""
    equal = va == vb
    if va.dtype.kind == 'f':
        equal |= np.isnan(va) & np.isnan(vb)
    return equal.reshape(len(va), -1).all(axis=1)


def repeat_difference(series) -> str:
    """'' when every message of ``series`` repeating an earlier stamp has that first message's
    values exactly; otherwise which field differs and where."""
    stamps, first, inverse = np.unique(series.ns, return_index=True, return_inverse=True)
    if len(stamps) == len(series.ns):
        return ''
    for field in sorted(series.fields):
        values = np.asarray(series.fields[field])
        rows = _same(values, values[first[inverse]])
        if not rows.all():
            k = int(np.flatnonzero(~rows)[0])
            return (
                f'{field} of a repeated stamp t = {series.ns[k] * 1e-9:.6f} s differs from its '
                f'first message'
            )
    return ''


def compare_series(run: str, topic: str, x, y, prefix: bool) -> TopicComparison:
    sx, ix = _unique(x)
    sy, iy = _unique(y)
    for which, series in (('A', x), ('B', y)):
        detail = repeat_difference(series)
        if detail:
            return TopicComparison(run, topic, (len(sx), len(sy)), False, f'{which}: {detail}')
    if prefix:
        sy, iy = sy[: len(sx)], iy[: len(sx)]
    if not np.array_equal(sx, sy):
        n = min(len(sx), len(sy))
        differ = n and not np.array_equal(sx[:n], sy[:n])
        at = int(np.flatnonzero(sx[:n] != sy[:n])[0]) if differ else n
        return TopicComparison(
            run, topic, (len(sx), len(sy)), False, f'stamps differ from index {at}'
        )
    for field in sorted(x.fields):
        if field not in y.fields:
            return TopicComparison(
                run, topic, (len(sx), len(sy)), False, f'field {field} missing in B'
            )
        va, vb = np.asarray(x.fields[field])[ix], np.asarray(y.fields[field])[iy]
        if va.shape != vb.shape:
            return TopicComparison(
                run,
                topic,
                (len(sx), len(sy)),
                False,
                f'{field}: shape {va.shape} against {vb.shape}',
            )
        rows = _same(va, vb)
        if not rows.all():
            k = int(np.flatnonzero(~rows)[0])
            return TopicComparison(
                run,
                topic,
                (len(sx), len(sy)),
                False,
                f'{field} differs first at t = {sx[k] * 1e-9:.6f} s',
            )
    return TopicComparison(run, topic, (len(sx), len(sy)), True)


def compare_runs(
    a: Path, b: Path, prefix: bool = False, faults: bool = False
) -> list[TopicComparison]:
    from quad_ftc_experiment.bags.cdr import DECODED_TOPICS
    from quad_ftc_experiment.bags.reader import load_run

    out = []
    for name, bag_a, bag_b in bag_pairs(Path(a), Path(b)):
        if not (bag_b / 'metadata.yaml').exists():
            out.append(TopicComparison(name, '(bag)', (0, 0), False, f'{bag_b} missing'))
            continue
        ra, rb = load_run(bag_a), load_run(bag_b)
        for topic in DECODED_TOPICS:
            if topic in FAULT_TOPICS and not faults:
                continue
            try:
                x, y = ra[topic], rb[topic]
            except KeyError:
                continue
            if not x.fields and not y.fields:
                continue  # not published in either run (smc has no observer)
            if not x.fields or not y.fields:
                out.append(TopicComparison(name, topic, (0, 0), False, 'recorded in one run only'))
                continue
            out.append(compare_series(name, topic, x, y, prefix))
    return out


def main(argv=None) -> int:
    """The command line; Ctrl-C ends it with exit code 130 and one line
    (quad_ftc_experiment.host.processes.run_command)."""
    from quad_ftc_experiment.host import processes

    return processes.run_command('compare_runs', command_line, argv)


def command_line(argv) -> int:
    """:func:`main` inside its signal handling."""
    ap = argparse.ArgumentParser(prog='compare_runs', description=__doc__.split('\n\n')[0])
    ap.add_argument('a', type=Path)
    ap.add_argument('b', type=Path)
    ap.add_argument(
        '--prefix', action='store_true', help="A's stamps need only be a leading part of B's"
    )
    ap.add_argument(
        '--faults', action='store_true', help='compare fault/lambda and fault/state too'
    )
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        rows = compare_runs(args.a, args.b, args.prefix, args.faults)
    except (ValueError, OSError) as exc:
        print(f'compare_runs: error: {exc}', file=sys.stderr)
        return 2
    runs = sorted({r.run for r in rows})
    for run in runs:
        mine = [r for r in rows if r.run == run]
        bad = [r for r in mine if not r.identical]
        print(
            f'{run}: {len(mine) - len(bad)} of {len(mine)} topics identical'
            + (f' ({max(r.stamps[0] for r in mine)} stamps at most)' if mine else '')
        )
        for r in bad:
            print(f'  DIFFERENT {r.topic}: {r.detail} (stamps {r.stamps[0]} / {r.stamps[1]})')
    same = all(r.identical for r in rows) and bool(rows)
    print('compare_runs: identical' if same else 'compare_runs: DIFFERENT')
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())

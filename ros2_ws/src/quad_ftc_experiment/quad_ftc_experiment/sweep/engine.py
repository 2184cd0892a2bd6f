"""Parameter sweeps on Dask: ``scripts/sweep.py SPEC [--workers N] [--scheduler ADDRESS]
[--through-ros] [--out DIR] [--resume]`` (``ros2 run quad_ftc_experiment sweep``); ``--bench``
measures its speed.

SPEC is a name in ``scenarios/sweeps/`` or a path (format: :mod:`quad_ftc_experiment.sweep.spec`).
The cases are generated and given their effective parameters here, flown by Dask workers
(:func:`quad_ftc_experiment.sweep.case.run_case`: headless by default, through the node processes
with ``--through-ros``), and each row is appended to ``<out>/cases.csv`` the moment it comes back
(:mod:`quad_ftc_experiment.sweep.table`); at the end ``<out>/cases.parquet`` and
``<out>/report.md`` (:mod:`quad_ftc_experiment.sweep.report`). One line shows the progress.

Engine: by default an embedded ``distributed.LocalCluster``, one worker process per core
(``threads_per_worker=1``, ``processes=True``, no dashboard), started and stopped here, also on
Ctrl-C (exit code 130) or SIGTERM (143). ``--scheduler tcp://HOST:PORT`` submits to a running
cluster instead (``dask scheduler`` and ``dask worker`` started in this project's environment,
docs/sweeps.md); it is left running.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import logging
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid

from quad_ftc_experiment.config import paths
from quad_ftc_experiment.host import processes
from quad_ftc_experiment.host.machine import machine
from quad_ftc_experiment.sweep.case import THROUGH_ROS_LINK_REFUSAL, column_names, run_case
from quad_ftc_experiment.sweep.spec import SweepSpecError, generate_cases, load_spec
from quad_ftc_experiment.sweep.table import Journal, TableError, columns_for, write_parquet

BENCH_CASES = 60  # cases per bench configuration (about 10 s of sim each)
BENCH_ROUNDS = 3  # the engines alternate this many times
STOP_GRACE_S = 5.0  # external processes: SIGTERM, then SIGKILL after this
WORKER_WAIT_S = 600.0  # --scheduler without workers yet: wait this long for the first one
# an external cluster's processes: SIGTERM (a dask worker's nanny stops its worker), then the
# group's SIGKILL, the nanny's worker process included
CLUSTER_STOP_STEPS = ((signal.SIGTERM, STOP_GRACE_S), (signal.SIGKILL, 3.0))


class EngineError(RuntimeError):
    """The Dask cluster cannot fly cases; the message says why and what to do."""


# ----- engine -----------------------------------------------------------------------------------
def _worker_cpu_s() -> float:
    """CPU time [s] this (worker) process has used, user + system."""
    t = os.times()
    return t.user + t.system


def _quiet_interrupt_plugin():
    """A worker plugin that gives a LocalCluster's worker processes a no-op SIGINT handler.

    Ctrl-C reaches every process of the terminal's process group; without this, each worker dies
    on it with a traceback while the sweep closes the cluster in order anyway. A Python-level
    handler (not SIG_IGN) is reset by exec, so node processes that a ``--through-ros`` worker
    starts still stop on the launcher's SIGINT.
    """
    from distributed.diagnostics.plugin import WorkerPlugin

    class QuietInterrupt(WorkerPlugin):
        name = 'quad-ftc-quiet-interrupt'

        def setup(self, worker):
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, lambda signum, frame: None)

    return QuietInterrupt()


@contextlib.contextmanager
def engine(workers: int | None = None, scheduler: str | None = None):
    """``(client, description)``: a Client on an embedded LocalCluster (closed on exit, however
    the block ends) or on the cluster at ``scheduler`` (left running).

    The LocalCluster spawns its worker processes, and a spawned process imports the caller's
    main module again: a program that starts one must guard its entry with ``if __name__ ==
    '__main__'`` (as scripts/sweep.py does; pytest's ``scripts/run_tests.py`` does not, so tests
    run sweeps as processes)."""
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout='30s') as client:
            n = _check_external(client, scheduler)
            yield client, f'external scheduler {scheduler} ({n} workers)'
        return
    n = workers or os.cpu_count() or 1
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        client.register_plugin(_quiet_interrupt_plugin())
        yield client, f'LocalCluster, {n} worker process{"es" if n > 1 else ""} x 1 thread'


def _check_external(client, scheduler: str) -> int:
    """The workers of the cluster at ``scheduler`` (waiting for the first one): how many; an
    EngineError when none joins or they cannot import this package."""
    if not client.nthreads():  # e.g. batch jobs still queued: wait for the first worker
        _say(f'waiting (at most {WORKER_WAIT_S:g} s) for a worker to join {scheduler}')
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            raise EngineError(
                f'no worker joined {scheduler} in {WORKER_WAIT_S:g} s (start dask '
                f'workers: docs/sweeps.md)'
            ) from None
    try:  # unpickling a function of this package on every worker imports the package there
        client.run(_worker_cpu_s)
    except Exception as exc:  # noqa: BLE001 - whatever the worker says, it cannot fly cases
        raise EngineError(
            f'the workers of {scheduler} cannot import quad_ftc_experiment '
            f"({type(exc).__name__}: {exc}); start them in this project's "
            f'environment (docs/sweeps.md)'
        ) from None
    return len(client.nthreads())


class Progress:
    """The one progress line: cases done of total, failures, rate and ETA (tqdm)."""

    def __init__(self, total: int, done: int, stream=sys.stderr):
        from tqdm import tqdm

        tty = stream.isatty()
        self.errors = self.diverged = 0
        self.bar = tqdm(
            total=total,
            initial=done,
            unit='case',
            desc='sweep',
            file=stream,
            mininterval=0.5 if tty else 15.0,
            dynamic_ncols=tty,
            ascii=not tty,
            postfix=self._text(),
            bar_format='{desc}: {n_fmt}/{total_fmt} cases{postfix} [{elapsed}, '
            'ETA {remaining}, {rate_fmt}]',
        )

    def _text(self) -> str:
        return f'{self.errors} errors, {self.diverged} diverged'

    def _postfix(self):
        self.bar.set_postfix_str(self._text(), refresh=False)

    def update(self, row: dict) -> None:
        self.errors += row['status'] == 'error'
        self.diverged += row['status'] == 'diverged'
        self._postfix()
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def fly(
    client,
    cases: list,
    journal: Journal,
    through_ros: bool = False,
    flights_dir: Path | None = None,
    keep_bags: bool = False,
    progress: Progress | None = None,
) -> int:
    """Submit ``cases``, append each row to ``journal`` as it arrives; returns the rows written. A
    worker that dies under a case makes that case an ``error`` row; the other cases go on."""
    from distributed import as_completed

    from quad_ftc_experiment.sweep.case import error_row, finish_row

    by_key = {}
    futures = []
    for case in cases:
        key = f'case-{case["case_id"]}-{uuid.uuid4().hex[:8]}'
        fut = client.submit(
            run_case,
            case,
            through_ros,
            str(flights_dir) if flights_dir else None,
            keep_bags,
            key=key,
            pure=False,
        )
        by_key[key] = case
        futures.append(fut)
    written = 0
    try:
        for fut in as_completed(futures):
            case = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the case failed
                row = finish_row(case, error_row(case, f'{type(exc).__name__}: {exc}'), 0.0)
            journal.append(row)
            written += 1
            if progress is not None:
                progress.update(row)
            fut.release()
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)
    return written


# ----- the command ------------------------------------------------------------------------------
def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument(
        'spec', nargs='?', help='sweep spec: a name in scenarios/sweeps/ or a YAML path'
    )
    ap.add_argument(
        '--workers',
        type=int,
        default=None,
        metavar='N',
        help='LocalCluster worker processes (default: one per core)',
    )
    ap.add_argument(
        '--scheduler',
        metavar='ADDRESS',
        help='submit to this Dask scheduler (tcp://HOST:PORT) instead of starting a LocalCluster',
    )
    ap.add_argument(
        '--through-ros',
        action='store_true',
        help='fly each case through the node processes in lockstep (recorded) instead of headless',
    )
    ap.add_argument(
        '--keep-bags', action='store_true', help='with --through-ros: keep <out>/flights/<case>/'
    )
    ap.add_argument(
        '--out',
        help='output directory (default runs/sweep-<spec>-<YYYYmmdd-HHMMSS>); with '
        '--bench the JSON file of the measurement (default '
        'runs/sweep-bench-<time>.json)',
    )
    ap.add_argument(
        '--resume', action='store_true', help='continue the sweep in --out: skip finished cases'
    )
    ap.add_argument(
        '--no-report', action='store_true', help='do not write report.md and its figures'
    )
    ap.add_argument(
        '--bench',
        action='store_true',
        help='measure cases per minute with 1 and 2 LocalCluster workers and with an '
        'external scheduler + 2 workers on localhost (SPEC default '
        'loe_severity, its first --bench-cases noisy-profile cases), '
        '--bench-rounds times',
    )
    ap.add_argument('--bench-cases', type=int, default=BENCH_CASES, metavar='N')
    ap.add_argument(
        '--bench-rounds',
        type=int,
        default=BENCH_ROUNDS,
        metavar='N',
        help=f'rounds of the three engines (default {BENCH_ROUNDS})',
    )
    return ap.parse_args(argv)


def _say(text: str) -> None:
    print(f'sweep: {text}', file=sys.stderr, flush=True)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return processes.run_command('sweep', bench if args.bench else sweep, args)


def open_sweep(args):
    """The spec, its cases, the output directory and its journal; None after a one-line error
    (exit code 2)."""
    if not args.spec:
        _say('error: give a sweep spec (a name in scenarios/sweeps/ or a path)')
        return None
    try:
        spec = load_spec(args.spec)
        cases = generate_cases(spec)
    except SweepSpecError as exc:
        _say(f'error: {exc}')
        return None
    if args.through_ros and spec.link is not None:
        _say(f'error: {spec.path}: link: {THROUGH_ROS_LINK_REFUSAL}')
        return None
    if args.workers is not None and args.workers < 1:
        _say('error: --workers must be >= 1')
        return None
    stamp = _dt.datetime.now().strftime('%Y%m%d-%H%M%S')
    out = Path(args.out) if args.out else paths.runs_dir() / f'sweep-{spec.name}-{stamp}'
    n_faults = 2 if spec.second_fault is not None else 1
    columns = columns_for(spec.columns, column_names(spec.metrics, n_faults))
    try:
        journal = Journal(out / 'cases.csv', columns, resume=args.resume)
    except TableError as exc:
        _say(f'error: {exc}')
        return None
    foreign = journal.done - {c['case_id'] for c in cases}
    if foreign:
        journal.close()
        _say(
            f'error: {out / "cases.csv"} holds {len(foreign)} rows of cases this spec does not '
            f'make (an edited spec or another code version?): give another --out'
        )
        return None
    return spec, cases, out, columns, journal


def fly_all(args, cases: list, todo: list, out: Path, journal: Journal) -> tuple[int, str]:
    """Fly ``todo`` on the engine; the exit code so far (0, 1 for an engine error, 128 + the
    signal when interrupted) and the engine's description."""
    description = ''
    progress = None
    try:
        with engine(args.workers, args.scheduler) as (client, description):
            _say(f'engine: {description}')
            progress = Progress(len(cases), len(cases) - len(todo))
            fly(client, todo, journal, args.through_ros, out / 'flights', args.keep_bags, progress)
            progress.close()
    except KeyboardInterrupt as exc:
        if progress is not None:
            progress.close()
        _say(
            f'{processes.interrupt_word(exc)}: {len(journal.rows)} of {len(cases)} cases are '
            f'in {out / "cases.csv"}; the workers are stopped; continue with --resume --out '
            f'{out}'
        )
        return processes.exit_code(exc), description
    except (OSError, EngineError) as exc:  # e.g. no scheduler at --scheduler, no usable worker
        if progress is not None:
            progress.close()
        _say(f'error: {exc}')
        return 1, description
    finally:
        journal.close()
    return 0, description


def sweep(args) -> int:
    """The command after parsing (without ``--bench``): fly the cases not done yet, then the
    table and the report."""
    opened = open_sweep(args)
    if opened is None:
        return 2
    spec, cases, out, columns, journal = opened
    todo = [c for c in cases if c['case_id'] not in journal.done]
    (out / 'spec.yaml').write_text(spec.text)
    how = 'through the node processes' if args.through_ros else 'headless'
    _say(
        f'{spec.name}: {len(cases)} cases ({len(cases) - len(todo)} done before, {len(todo)} to '
        f'fly, {how}) -> {out}'
    )
    t0 = time.monotonic()
    code, description = fly_all(args, cases, todo, out, journal)
    wall = time.monotonic() - t0
    rows = journal.rows
    meta = {
        'spec': spec.name,
        'spec_path': str(spec.path),
        'cases': len(cases),
        'rows': len(rows),
        'engine': description,
        'through_ros': args.through_ros,
        'wall_s': round(wall, 1),
        'code_version': paths.code_version(),
        'finished': code == 0,
        'status': {s: sum(r['status'] == s for r in rows) for s in ('ok', 'diverged', 'error')},
    }
    (out / 'sweep.json').write_text(json.dumps(meta, indent=1))
    if code != 0:
        return code
    write_parquet(columns, rows, out / 'cases.parquet')
    errors = meta['status']['error']
    _say(
        f'{len(rows)} cases in {wall:.0f} s: {meta["status"]["ok"]} ok, '
        f'{meta["status"]["diverged"]} diverged, {errors} errors; table {out / "cases.parquet"}'
    )
    if errors:
        first = next(r for r in rows if r['status'] == 'error')
        _say(f'first error (case {first["case_id"]}): {first["message"][:300]}')
    if not args.no_report:
        from quad_ftc_experiment.sweep.report import write_report

        report_path = write_report(spec, rows, out, meta)
        _say(f'report {report_path}')
    return 1 if errors else 0


# ----- external cluster (bench, docs) ------------------------------------------------------------
class ExternalCluster:
    """A ``dask scheduler`` and ``n_workers`` ``dask worker`` processes on localhost, in this
    process's environment, each in its own process group; stopped (SIGTERM, then SIGKILL) on
    exit."""

    def __init__(self, n_workers: int, workdir: Path):
        self.n_workers = n_workers
        self.workdir = Path(workdir)
        self.procs: list[subprocess.Popen] = []
        self.address = ''

    def _start(self, args: list, name: str) -> subprocess.Popen:
        with open(self.workdir / f'{name}.log', 'w') as log:
            proc = processes.start(
                [sys.executable, '-m', *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        self.procs.append(proc)
        return proc

    def __enter__(self) -> 'ExternalCluster':
        self.workdir.mkdir(parents=True, exist_ok=True)
        sched_file = self.workdir / 'scheduler.json'
        sched_file.unlink(missing_ok=True)
        try:
            self._start(
                [
                    'distributed.cli.dask_scheduler',
                    '--host',
                    '127.0.0.1',
                    '--port',
                    '0',
                    '--no-dashboard',
                    '--scheduler-file',
                    str(sched_file),
                ],
                'scheduler',
            )
            deadline = time.monotonic() + 30.0
            while not sched_file.exists():
                if time.monotonic() > deadline or self.procs[0].poll() is not None:
                    raise RuntimeError(
                        f'the dask scheduler did not start (log {self.workdir / "scheduler.log"})'
                    )
                time.sleep(0.1)
            time.sleep(0.1)  # (written at once, but read only a complete file)
            self.address = json.loads(sched_file.read_text())['address']
            for i in range(self.n_workers):
                self._start(
                    [
                        'distributed.cli.dask_worker',
                        self.address,
                        '--nworkers',
                        '1',
                        '--nthreads',
                        '1',
                        '--no-dashboard',
                        '--name',
                        f'quad-ftc-{i}',
                    ],
                    f'worker-{i}',
                )
            from distributed import Client

            with Client(self.address, timeout='30s') as client:
                client.wait_for_workers(self.n_workers, timeout=60)
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        """Every process group stopped and reaped, the workers listed first."""
        processes.stop_groups(list(reversed(self.procs)), CLUSTER_STOP_STEPS)
        self.procs.clear()


# ----- bench ------------------------------------------------------------------------------------
def _bench_one(
    label: str,
    cases: list,
    columns: list,
    workdir: Path,
    workers: int | None = None,
    external: int = 0,
) -> dict:
    """Fly ``cases`` on one engine; cases per minute from the first submission to the last row
    (the engine's start and stop are timed apart), and the share of a core each worker got
    meanwhile (its CPU time over the wall time: below 1 when other processes of the machine
    competed for the cores)."""
    out = workdir / label
    journal = Journal(out / 'cases.csv', columns, resume=False)
    t_start = time.monotonic()
    with contextlib.ExitStack() as stack:
        address = None
        if external:
            address = stack.enter_context(ExternalCluster(external, out / 'cluster')).address
        client, description = stack.enter_context(engine(workers, address))
        t_ready = time.monotonic()
        cpu0 = client.run(_worker_cpu_s)
        fly(client, cases, journal)
        t_done = time.monotonic()
        cpu1 = client.run(_worker_cpu_s)
    t_stopped = time.monotonic()
    journal.close()
    flying = t_done - t_ready
    used = [cpu1[w] - cpu0[w] for w in sorted(cpu0) if w in cpu1]
    share = [round(u / flying, 2) for u in used]
    return {
        'label': label,
        'engine': description,
        'cases': len(cases),
        'flying_s': round(flying, 2),
        'cases_per_min': round(60.0 * len(cases) / flying, 1),
        'start_s': round(t_ready - t_start, 2),
        'stop_s': round(t_stopped - t_done, 2),
        'worker_core_share': share,
        'cpu_s_per_case': round(sum(used) / len(cases), 3),
        'rows': journal.rows,
        'errors': sum(r['status'] == 'error' for r in journal.rows),
    }


BENCH_ENGINES = (
    ('local-1', {'workers': 1}),
    ('local-2', {'workers': 2}),
    ('external-2', {'external': 2}),
)


def bench(args) -> int:
    """``--bench``: the same cases on each engine, in ``--bench-rounds`` rounds (the engines
    alternate, so a slow minute of a shared machine does not fall on one engine only); the scaling
    is local-2 over local-1 of the same round, its median over the rounds is the figure."""
    try:
        spec = load_spec(args.spec or 'loe_severity')
        cases = [c for c in generate_cases(spec) if c['seed_dependent']][: args.bench_cases]
    except SweepSpecError as exc:
        _say(f'error: {exc}')
        return 2
    columns = columns_for(spec.columns, column_names(spec.metrics, 2 if spec.second_fault else 1))
    sim = sum(c['duration_s'] for c in cases)
    _say(
        f'bench: {len(cases)} cases of {spec.name} ({sim:.0f} s of sim time), '
        f'{len(BENCH_ENGINES)} engines, {args.bench_rounds} rounds'
    )
    load0 = os.getloadavg()
    try:
        runs = bench_rounds(args, cases, columns)
    except KeyboardInterrupt as exc:
        _say(
            f'bench {processes.interrupt_word(exc)}; every worker and scheduler it started is '
            f'stopped'
        )
        return processes.exit_code(exc)
    report = bench_report(args, spec, cases, sim, runs, load0)
    print_bench(report, runs)
    path = (
        Path(args.out)
        if args.out
        else paths.runs_dir() / f'sweep-bench-{_dt.datetime.now():%Y%m%d-%H%M%S}.json'
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1))
    _say(f'wrote {path}')
    return 0 if report['identical_tables'] and not any(r['errors'] for r in runs) else 1


def bench_rounds(args, cases: list, columns: list) -> list[dict]:
    """Every round of every engine, in a temporary directory removed afterwards."""
    runs = []
    with tempfile.TemporaryDirectory(prefix='quad_ftc_sweep_bench-') as tmp:
        for k in range(1, args.bench_rounds + 1):
            for label, kw in BENCH_ENGINES:
                r = _bench_one(f'{label}-{k}', cases, columns, Path(tmp), **kw)
                r.update(round=k, engine_label=label)
                _say(
                    f'round {k}, {label}: {r["cases_per_min"]} cases/min ({r["engine"]}; '
                    f'{r["flying_s"]} s flying, start {r["start_s"]} s, stop {r["stop_s"]} s, '
                    f'core share per worker {r["worker_core_share"]}, {r["cpu_s_per_case"]} CPU '
                    f's per case, {r["errors"]} errors)'
                )
                runs.append(r)
    return runs


def bench_report(args, spec, cases: list, sim: float, runs: list, load0) -> dict:
    """The bench's JSON: the machine, the runs, the median rates and the 1 -> 2 workers
    scaling."""
    import statistics

    from quad_ftc_experiment.sweep.table import result_key

    same = len({frozenset(map(result_key, r['rows'])) for r in runs}) == 1
    by = {(r['round'], r['engine_label']): r for r in runs}
    rounds = range(1, args.bench_rounds + 1)
    scalings = [
        by[(k, 'local-2')]['cases_per_min'] / by[(k, 'local-1')]['cases_per_min'] for k in rounds
    ]
    summary = {
        label: statistics.median(by[(k, label)]['cases_per_min'] for k in rounds)
        for label, _ in BENCH_ENGINES
    }
    return {
        'date': _dt.datetime.now().isoformat(timespec='minutes'),
        'machine': machine(),
        'load_average_at_start': [round(x, 2) for x in load0],
        'load_average_at_end': [round(x, 2) for x in os.getloadavg()],
        'spec': spec.name,
        'cases': len(cases),
        'sim_s': sim,
        'runs': [{k: v for k, v in r.items() if k != 'rows'} for r in runs],
        'median_cases_per_min': summary,
        'scaling_per_round': [round(x, 2) for x in scalings],
        'scaling_1_to_2_workers': round(statistics.median(scalings), 2),
        'identical_tables': same,
    }


def print_bench(report: dict, runs: list) -> None:
    """The bench's table, medians, scaling and machine on stdout."""
    print(
        '\n| round | engine | cases/min | flying [s] | engine start / stop [s] | core share per '
        'worker | CPU s per case |\n|---|---|---|---|---|---|---|'
    )
    for r in runs:
        print(
            f'| {r["round"]} | {r["engine"]} | {r["cases_per_min"]} | {r["flying_s"]} | '
            f'{r["start_s"]} / {r["stop_s"]} | {", ".join(map(str, r["worker_core_share"]))} | '
            f'{r["cpu_s_per_case"]} |'
        )
    summary = report['median_cases_per_min']
    print('\nmedian cases/min: ' + ', '.join(f'{label} {v:g}' for label, v in summary.items()))
    scalings = report['scaling_per_round']
    print(
        f'scaling 1 -> 2 LocalCluster workers per round: '
        f'{", ".join(f"{x:.2f}" for x in scalings)}; median '
        f'{report["scaling_1_to_2_workers"]:.2f}x; the {len(runs)} tables are '
        f'{"identical" if report["identical_tables"] else "NOT identical"} (wall time aside)'
    )
    m = report['machine']
    print(
        f'machine: {m["cpu"]}, {m["cores"]} cores, Python {m["python"]}, kernel {m["kernel"]}; '
        f'load average (1, 5, 15 min) at start {report["load_average_at_start"]}, at end '
        f'{report["load_average_at_end"]}'
    )

"""The bench's markdown table (:mod:`quad_ftc_experiment.bench.benchmark` writes the numbers to
bench.json; this prints them): one row per measurement, then the rows that read the runs against
the transport's floor."""

from __future__ import annotations

import itertools

import numpy as np

from quad_ftc_experiment.host import placement

LOCKSTEP_PARTS = (
    ('a1_lockstep', '(a1) lockstep, 3 node processes'),
    ('a2_lockstep_recorded', '(a2) lockstep + recorder'),
    ('a3_lockstep_fifo', '(a3) lockstep, plant + controller SCHED_FIFO'),
    ('a4_lockstep_free', '(a4) lockstep, 3 node processes, placement free'),
    ('a5_cores_removed', '(a5) as (a1), cores removed'),
    ('a6_cores_removed_recorded', '(a6) as (a2), cores removed'),
)


def _pcts(d, unit='us', scale=1.0) -> str:
    if not d:
        return 'n/a'
    return f'{d["p50"] * scale:.0f} / {d["p99"] * scale:.0f} / {d["max"] * scale:.0f} {unit}'


def _missed_at(times) -> str:
    """Where the missed deadlines were (plant time of the first few): one burst or spread out."""
    if not times:
        return ''
    shown = ', '.join(f'{t:g}' for t in times[:6])
    return f'; missed at t = {shown}{", ..." if len(times) > 6 else ""} s'


def _ratio(x: dict, period_us: float = 2000.0) -> str:
    """RTF over the bound of the two adjacent floors: mid (of their mean), low-high, the
    floors."""
    h = x.get('floors_us')
    if not h or not x.get('rtf'):
        return 'n/a'
    r = [x['rtf'] * 2 * v / period_us for v in h]
    m = x.get('floor_means_us')
    mean = (
        (
            f"; over the floors' mean hop ({m[0]:.0f} / {m[1]:.0f} us), as the RTF is a mean: "
            f'{x["rtf"] * (m[0] + m[1]) / period_us:.2f}'
        )
        if m
        else ''
    )
    return (
        f'{x["rtf"] * (h[0] + h[1]) / period_us:.2f} ({min(r):.2f}-{max(r):.2f}; bound '
        f'{period_us / (h[0] + h[1]):.2f}, one-way p50 {h[0]:.0f} us before / '
        f'{h[1]:.0f} us after{mean})'
    )


def _faults(pf: dict | None) -> str:
    if not pf:
        return 'n/a'
    return ', '.join(f'{n} {v["major"]}' for n, v in sorted(pf.items()))


def print_table(r: dict) -> None:
    """The machine line and the whole table of a bench's results ``r``."""
    m = r['machine']
    print(
        f'\nmachine: {m["cpu"]}, {m["cores"]} cores, load average at start '
        f'{m["load_at_start"][0]:.2f}; bench {r.get("bench_wall_s", 0):.0f} s'
    )
    print('\n| part | measurement | value |\n|---|---|---|')
    for key, label in LOCKSTEP_PARTS:
        if r.get(key):
            print_lockstep_rows(label, r[key])
    misses = {(m['part'], m['controller']): m for m in r.get('miss_check', [])}
    for key in sorted(k for k in r if k.startswith('b_realtime')):
        print_realtime_rows(realtime_tag(key), r[key], key, misses)
    for row in load_rows(r, misses):
        print(row)
    for row in against_rows(r):
        print(row)
    print_core_and_floor_rows(r)
    for row in floor_ratios(r):
        print(row)


def print_lockstep_rows(label: str, a: dict) -> None:
    """The rows of one lockstep part (a1)-(a6)."""
    for ctl, x in a['runs'].items():
        split = (
            f'; per step {x["wait_us_per_step"]} us waiting + {x["plant_us_per_step"]} us '
            f'in the plant'
            if 'wait_us_per_step' in x
            else ''
        )
        print(
            f'| {label} | `{ctl}` {x["sim_s"]:.0f} s sim | RTF {x["rtf"]:.2f} '
            f'({x["wall_s"]:.1f} s wall, {x["steps_per_s"]} steps/s{split}) |'
        )
        own = a.get('placement', 'free')
        print(
            f'| {label} | `{ctl}` RTF / RTF bound of the adjacent floors ({own} placement, the '
            f"run's) | {_ratio(x)} |"
        )
        c = x.get('cpu')
        if c:
            each = ', '.join(f'{n} {v:.0f}' for n, v in sorted(c['us_per_step'].items()))
            print(
                f'| {label} | `{ctl}` CPU per step, every thread of each process (procstat) | '
                f'{each}; total {c["total_us"]:.0f} us (on {c["cpus"]} CPUs no step under '
                f'{c["min_step_us"]:.0f} us); plant + controller {c["pair_us"]:.0f} us of the '
                f'{c["step_us"]:.0f} us step |'
            )
        o = x.get('other_floors')
        if o:
            print(
                f'| {label} | `{ctl}` RTF / RTF bound of the adjacent floors ({o["placement"]} '
                f'placement) | {_ratio({"rtf": x["rtf"], **o})} |'
            )
    print(
        f'| {label} | steal time, launcher wall (incl. start/stop) | {a["steal_pct"]:.1f} %, '
        f'{a["launcher_wall_s"]:.0f} s |'
    )


def realtime_tag(key: str) -> str:
    """The table's name of a real-time part's key: (b), (b#2), (b1k), (bload)."""
    rest = key[len('b_realtime') :].lstrip('_')
    if not rest:
        return '(b)'
    if rest.isdigit():
        return f'(b#{rest})'
    return '(b' + rest.replace('_', '#') + ')'


def _misses(m: dict | None) -> str:
    """A run's missed deadlines split by the platform watchers (realtime_checks.miss_check)."""
    if m is None:
        return 'not split (no miss check)'
    if m['explained'] is None:
        return f'not split ({m["by"]})'
    first = m.get('unexplained_first_s') or []
    where = f' (first at t = {", ".join(f"{t:g}" for t in first[:5])} s)' if first else ''
    return (
        f'**{m["unexplained"]} unexplained**{where}, {m["explained"]} explained by the platform '
        f'watchers ({100.0 * m["unexplained"] / max(1, m["steps"] or 1):.3f} % of the deadlines '
        'unexplained)'
    )


def print_realtime_rows(tag: str, b: dict, key: str = '', misses: dict | None = None) -> None:
    """The rows of one real-time part (b), (b#n), (b1k), (bload)."""
    period_ms = 1e3 / float(b.get('control_rate_hz', 500.0))
    for ctl, x in b['runs'].items():
        s = x.get('realtime') or {}
        row = f'| {tag} real time `{ctl}`'
        hz = (
            f'{s.get("plant_rate_hz", 0):.1f} / {s.get("imu_rate_hz", 0):.1f} / '
            f'{s.get("control_rate_hz") or 0:.1f} Hz'
        )
        print(f'{row} {x["sim_s"]:.0f} s | plant / IMU / control rate | {hz} |')
        print(
            f'{row} | control-period jitter p50 / p99 / max (command inter-arrival - '
            f'{period_ms:g} ms) | {_pcts(s.get("command_period_jitter_us"))} |'
        )
        print(
            f'{row} | plant wake-up lateness p50 / p99 / max | '
            f'{_pcts(s.get("tick_lateness_us"))} |'
        )
        at = s.get('max_latency_at_s')
        where = f' (max at t = {at:.3f} s)' if at is not None else ''
        print(
            f'{row} | IMU-to-command latency p50 / p99 / max | '
            f'{_pcts(s.get("imu_to_command_latency_us"))}{where} |'
        )
        print(
            f'{row} | missed control deadlines / late ticks / final error | '
            f'{s.get("missed_deadlines")} of {s.get("steps")} / {s.get("late_ticks")} / '
            f'{x["final_attitude_error_deg"]:.4f} deg{_missed_at(s.get("missed_at_s"))} |'
        )
        print(
            f'{row} | missed deadlines, by the platform watchers | '
            f'{_misses((misses or {}).get((key, ctl)))} |'
        )
        c = x.get('cpu')
        if c:
            each = ', '.join(f'{n} {v:.0f}' for n, v in sorted(c['us_per_step'].items()))
            print(
                f'{row} | CPU per control period, every thread of each process (procstat) | '
                f'{each}; total {c["total_us"]:.0f} us of the {c["step_us"]:.0f} us period '
                f'({c["total_us"] / (c["cpus"] * c["step_us"]):.0%} of {c["cpus"]} CPUs) |'
            )
        gaps = s.get('command_gaps') or {}
        shown = ', '.join(f'{g:.0f} ms at t = {t:g} s' for t, g in gaps.get('first', [])[:4])
        print(
            f'{row} | command gaps > {gaps.get("threshold_ms", 20):g} ms | '
            f'{gaps.get("count", "n/a")}{": " + shown if shown else ""} |'
        )
        print(
            f'{row} | major page faults while stepping, per process | '
            f'{_faults(x.get("page_faults"))} |'
        )
    load = b.get('load')
    busy = (
        f', background busy loop {load["share_of_one_cpu"]:.2f} of a CPU'
        if load
        else ', no background load'
    )
    print(
        f'| {tag} real time | SCHED_FIFO, recorder, steal time, load | '
        f'{"yes" if b["fifo"] else "no"}, {"yes" if b["recording"] else "no"}, '
        f'{b["steal_pct"]:.1f} %{busy} |'
    )


def load_rows(r: dict, misses: dict) -> list[str]:
    """500 Hz misses without and with the background load, side by side (per controller)."""
    loaded = r.get('b_realtime_load')
    if not loaded:
        return []
    quiet_keys = sorted(k for k in r if k == 'b_realtime' or k[len('b_realtime_') :].isdigit())
    rows = []
    for ctl in loaded['runs']:
        with_load = misses.get(('b_realtime_load', ctl))
        without = [misses.get((k, ctl)) for k in quiet_keys]
        without = [m for m in without if m is not None]

        def said(m):
            return f'{m["missed"]} ({m["unexplained"]} unexplained) of {m["steps"]}'

        before = '; '.join(said(m) for m in without) or 'no (b) run'
        after = said(with_load) if with_load else 'n/a'
        rows.append(
            f'| (bload) against (b) | `{ctl}` 500 Hz missed deadlines without / with a 1-CPU '
            f'busy loop | {before} / {after} |'
        )
    return rows


def against_rows(r: dict) -> list[str]:
    """Each run's CPU per step (all processes, and the recorder's) over that of the same part and
    controller in the ``--against`` file (bench.against)."""
    ref = r.get('against')
    if not ref:
        return []
    here = r['machine']['cpu']
    kind = '' if ref['machine'] is None or ref['machine'] in here else ' (ANOTHER MACHINE KIND)'
    rows = []
    for key, runs in ref['parts'].items():
        for ctl, then in runs.items():
            now = ((r.get(key) or {}).get('runs') or {}).get(ctl, {}).get('cpu')
            if not now:
                continue
            total, total_then = now['total_us'], then['total_us']
            text = f'{total:.0f} / {total_then:.0f} us = {total / total_then:.2f}'
            rec_then = (then.get('us_per_step') or {}).get('recorder')
            rec_now = now['us_per_step'].get('recorder')
            if rec_then and rec_now is not None:
                text += f'; recorder {rec_now:.0f} / {rec_then:.0f} us = {rec_now / rec_then:.2f}'
            rows.append(
                f'| against {ref["file"]}{kind} | {key} `{ctl}` CPU per step (real time: per '
                f'period), all processes, this run / then | {text} |'
            )
    return rows


def print_core_and_floor_rows(r: dict) -> None:
    """The rows of the parts without the launcher: (c), (d), (e), (f)."""
    for name, c in (r.get('c_headless') or {}).items():
        print(
            f'| (c) headless | `{name}` {c["sim_s"]:.0f} s scenario | RTF {c["rtf"]:.1f} '
            f'({c["wall_s"]:.1f} s wall) |'
        )
    for profile, by_controller in (r.get('sweep_headless') or {}).items():
        for name, c in by_controller.items():
            print(
                f'| (sweep) headless, one core | `{name}` on `{profile}`, '
                f'{c["sim_s"]:.0f} s case | '
                f'{c["steps_per_s"]:,.0f} steps/s CPU ({c["steps_per_s_wall"]:,.0f} wall, '
                f'RTF {c["rtf"]:.1f}) |'
            )
    for name, d in (r.get('d_controller_step') or {}).items():
        print(
            f'| (d) controller step | `{name}` p50 / p99 | {d["p50_us"]:.1f} / '
            f'{d["p99_us"]:.1f} us |'
        )
    for key in ('e_pingpong', 'e_pingpong_waitset', 'e_pingpong_raw'):
        e = r.get(key)
        if e:
            print(
                f'| (e) rclpy ping-pong, 2 processes ({e["mode"]}) | one-way latency p50 / p99 '
                f'/ max | {e["p50_us"]:.0f} / {e["p99_us"]:.0f} / {e["max_us"]:.0f} us |'
            )
    f = r.get('f_cyclictest')
    if f and 'skipped' in f:
        print(f'| (f) platform floor | compiled FIFO loop | skipped: {f["skipped"]} |')
    elif f:
        print(
            f'| (f) platform floor, compiled 1 kHz loop {f["seconds"]:g} s (FIFO '
            f'{"yes" if f["fifo"] else "no"}) | wake-up lateness p50 / p99 / max | '
            f'{f["p50_us"]:.0f} / {f["p99_us"]:.0f} / {f["max_us"]:.0f} us |'
        )
        print(
            f'| (f) platform floor | wake-ups later than 0.5 / 1 / 2 ms | {f["over_500us"]} / '
            f'{f["over_1ms"]} / {f["over_2ms"]} of {f["wakeups"]} |'
        )


def floor_ratios(r: dict) -> list[str]:
    """Table rows that read (a) and (b) against the floor: a lockstep step is two hops (IMU out,
    command back) plus the Python on the path, so 2 ms / (2 x one-way p50) is the RTF this
    transport allows with no computation at all (the per-run ratios above use the floors measured
    right before and after each run); a real-time command is one hop after the IMU one. Also how
    much the floor moved."""
    rows = []
    for fifo, where in itertools.product((False, True), placement.MODES):
        floors = [
            f['p50_us']
            for f in r.get('floors', [])
            if bool(f.get('rt_priority')) == fifo and f.get('placement', 'free') == where
        ]
        if floors:
            rows.append(
                f'| floor (e) | adjacent floors, {where} placement'
                f'{" (SCHED_FIFO)" if fifo else ""}: {len(floors)} over the bench, '
                f'one-way p50 min / median / max | {min(floors):.0f} / '
                f'{float(np.median(floors)):.0f} / {max(floors):.0f} us (max / min '
                f'{max(floors) / min(floors):.2f}) |'
            )
    e = r.get('e_pingpong_raw') or r.get('e_pingpong_waitset')
    if e and e.get('p50_us'):
        rows.append(
            f'| floor (e) | RTF bound of two {e["mode"]} wait-set hops per 2 ms step, no '
            f"computation (the start's (e)) | {2000.0 / (2 * e['p50_us']):.2f} |"
        )
    rows += _latency_ratios(r)
    a = r.get('a1_lockstep')
    c = r.get('c_headless') or {}
    for ctl, x in ((a or {}).get('runs') or {}).items():
        if ctl in c and x.get('rtf'):
            rows.append(
                f'| ratio | (c) headless RTF / (a1) lockstep RTF, `{ctl}` | '
                f'{c[ctl]["rtf"] / x["rtf"]:.1f} |'
            )
    rows += _stall_rows(r)
    return rows


def _latency_ratios(r: dict) -> list[str]:
    """Each real-time run's IMU-to-command latency over its adjacent two-hop round trip."""
    rows = []
    for key in sorted(k for k in r if k.startswith('b_realtime')):
        for ctl, x in r[key]['runs'].items():
            lat = (x.get('realtime') or {}).get('imu_to_command_latency_us')
            h = x.get('floors_us')
            if lat and h:
                hop = 0.5 * (h[0] + h[1])
                rows.append(
                    f'| floor (e) | {realtime_tag(key)} `{ctl}` '
                    f'IMU-to-command latency p50 / p99 over the adjacent two-hop round '
                    f'trip | {lat["p50"] / (2 * hop):.2f} / '
                    f'{lat["p99"] / (2 * hop):.2f} |'
                )
    return rows


def _stall_rows(r: dict) -> list[str]:
    """The stall check's verdict on every real-time command gap."""
    rows = []
    for g in r.get('stall_check', []):
        verdict = 'explained by the platform' if g['explained'] else 'NOT explained: FLAGGED'
        seen = (
            f'platform late for {g["platform_covered_ms"]:.1f} ms of it (watchers, same run)'
            if 'platform_covered_ms' in g
            else f'(f) max {g["platform_max_ms"] or 0:.1f} ms'
        )
        rows.append(
            f'| stall check | {realtime_tag(g["part"])} '
            f'`{g["controller"]}` command gap {g["gap_ms"]:.0f} ms at t = '
            f'{g["at_s"]:g} s, {seen} | {verdict} |'
        )
    if 'stall_check' in r and not r['stall_check']:
        rows.append('| stall check | real-time command gaps > 20 ms in every (b) run | none |')
    return rows

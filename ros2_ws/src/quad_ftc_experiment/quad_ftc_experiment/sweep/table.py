"""The table of a sweep: one row per case, appended to ``<out>/cases.csv`` as each case finishes.

The CSV file is the journal: a row is written with one ``write`` and flushed when its case
finishes, so a killed sweep loses only the cases in flight (a row torn by a kill mid-write is cut
off and its case flown again on ``--resume``). Floats are written with ``repr`` (every digit;
``inf`` and ``nan`` as such), so a table read back is the table written, and two sweeps can be
compared value for value. When the sweep ends the same rows are written, typed, to
``<out>/cases.parquet`` (pyarrow).
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

STR_COLUMNS = {
    'case_id',
    'profile',
    'controller',
    'fault_pattern',
    'second_pattern',
    'model_shape',
    'link_direction',
    'link_loss_model',
    'status',
    'message',
}
INT_COLUMNS = {'fault_rotor', 'second_rotor', 'model_delay_offset_steps', 'seed'}
BOOL_COLUMNS = {'seed_dependent', 'success'}
# columns that differ between two runs of the same case (not part of a sweep's result)
RUN_COLUMNS = ('wall_s',)


class TableError(RuntimeError):
    """The output directory holds a table this sweep cannot continue; the message says why."""


def columns_for(axis_columns: list[str], metric_columns: list[str]) -> list[str]:
    return [
        'case_id',
        *axis_columns,
        'seed_dependent',
        'status',
        'success',
        *metric_columns,
        'sim_time_s',
        'wall_s',
        'message',
    ]


def kind(column: str) -> str:
    if column in STR_COLUMNS:
        return 'str'
    if column in INT_COLUMNS:
        return 'int'
    if column in BOOL_COLUMNS:
        return 'bool'
    return 'float'


def format_value(column: str, value) -> str:
    if value is None:
        return ''
    k = kind(column)
    if k == 'bool':
        return 'true' if value else 'false'
    if k == 'int':
        return str(int(value))
    if k == 'float':
        return repr(float(value))
    return ' | '.join(str(value).splitlines())


def parse_value(column: str, text: str):
    if text == '':
        return '' if column == 'message' else None
    k = kind(column)
    if k == 'bool':
        if text not in ('true', 'false'):
            raise ValueError(f'{column}={text!r} is not true/false')
        return text == 'true'
    if k == 'int':
        return int(text)
    if k == 'float':
        return float(text)
    return text


def _line(columns: list[str], values: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator='\n').writerow(values)
    return buf.getvalue()


def read_rows(path: Path) -> tuple[list[str], list[dict]]:
    """(columns, typed rows) of a journal; a torn last line (no newline) is left out."""
    text = Path(path).read_text()
    if text and not text.endswith('\n'):
        text = text[: text.rfind('\n') + 1]
    reader = csv.reader(io.StringIO(text))
    try:
        columns = next(reader)
    except StopIteration:
        return [], []
    rows = []
    for n, values in enumerate(reader, start=2):
        if len(values) != len(columns):
            raise TableError(f'{path}:{n}: {len(values)} fields, the header has {len(columns)}')
        rows.append({c: parse_value(c, v) for c, v in zip(columns, values)})
    return columns, rows


class Journal:
    """Appends rows to ``path``; with ``resume``, continues an existing journal of the same
    columns."""

    def __init__(self, path: Path, columns: list[str], resume: bool):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: list[dict] = []
        if self.path.exists() and self.path.stat().st_size > 0:
            if not resume:
                raise TableError(
                    f'{self.path} exists: --resume continues that sweep, or give another --out'
                )
            self._cut_torn_tail()
            have, self.rows = read_rows(self.path)
            if have != self.columns:
                raise TableError(
                    f'{self.path} has other columns than this spec makes (a '
                    f'different spec?): give another --out'
                )
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(_line(self.columns, self.columns))
        self._fh = open(self.path, 'a', encoding='utf-8')

    def _cut_torn_tail(self) -> None:
        data = self.path.read_bytes()
        if data and not data.endswith(b'\n'):
            with open(self.path, 'r+b') as fh:
                fh.truncate(data.rfind(b'\n') + 1)

    @property
    def done(self) -> set[str]:
        return {r['case_id'] for r in self.rows}

    def append(self, row: dict) -> None:
        missing = [c for c in self.columns if c not in row]
        if missing:
            raise KeyError(f'row of case {row.get("case_id")} lacks {missing}')
        self._fh.write(_line(self.columns, [format_value(c, row[c]) for c in self.columns]))
        self._fh.flush()  # in the OS's hands: a killed sweep keeps it (fsync is for power loss)
        self.rows.append({c: parse_value(c, format_value(c, row[c])) for c in self.columns})

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def write_parquet(columns: list[str], rows: list[dict], path: Path) -> Path:
    """The rows, typed (string, int64, float64, bool), as one Parquet file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {'str': pa.string(), 'int': pa.int64(), 'bool': pa.bool_(), 'float': pa.float64()}
    schema = pa.schema([(c, types[kind(c)]) for c in columns])
    table = pa.Table.from_pylist([{c: r[c] for c in columns} for r in rows], schema=schema)
    tmp = Path(path).with_suffix('.parquet.tmp')
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return Path(path)


def result_key(row: dict) -> tuple:
    """A row without what differs between two runs of the same case (wall time), NaN made
    comparable."""
    return tuple(
        (k, 'nan' if isinstance(v, float) and math.isnan(v) else v)
        for k, v in sorted(row.items())
        if k not in RUN_COLUMNS
    )

"""One loader for recorded runs: ``load_run(bag_path) -> Run`` with numpy arrays by topic.

Reads rosbag2 directories (``metadata.yaml`` + ``.mcap``): the MCAP chunks directly, or with
rosbags' ``AnyReader`` (the reference, and the fallback for what the direct reader does not
handle). A bag whose recorder was killed (no ``metadata.yaml``, MCAP without summary/footer) is
read with mcap's linear reader instead, up to the last complete record; :func:`repair_bag` rewrites
such a bag into a complete one that every tool opens.

Conventions: times ``t`` in s from the header stamps (sim time in lockstep), else from the log
time (``log_t``, always present); quaternions converted from ROS ``xyzw`` to scalar-first ``wxyz``
(docs/interfaces.md, "Quaternions"). No rclpy needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
from pathlib import Path
import struct

import numpy as np

from quad_ftc_common.stamps import sec_from_ns
from quad_ftc_common.topics import relative
from quad_ftc_control import registry
from quad_ftc_experiment.bags.cdr import (
    DECODED_TOPICS,
    decode_topic,
    deserialize_lenient,
    jazzy_typestore,
    named_fields,
)
from quad_ftc_experiment.bags.run_info import (
    custom_data,
    decode_controller,
    decode_hosts,
    decode_namespace,
    decode_run_info,
    decode_sequence_gaps,
)


@dataclass
class Series:
    """Arrays of one topic. ``t`` [s] header stamp (log time if the type has no header),
    ``log_t`` [s] bag log time; the decoded fields are attributes (and ``fields``)."""

    topic: str
    t: np.ndarray
    log_t: np.ndarray
    fields: dict = field(default_factory=dict)

    def __getattr__(self, name):
        fields = self.__dict__.get('fields', {})
        if name in fields:
            return fields[name]
        raise AttributeError(f'{self.topic!r} has no field {name!r} (has {sorted(fields)})')

    def __len__(self):
        return len(self.t)

    def window(self, t0: float, t1: float) -> 'Series':
        m = (self.t >= t0) & (self.t <= t1)
        return Series(
            self.topic, self.t[m], self.log_t[m], {k: v[m] for k, v in self.fields.items()}
        )


def _empty(topic: str) -> Series:
    return Series(topic, np.zeros(0), np.zeros(0), {})


@dataclass
class Run:
    """One recorded run.

    Attributes
    ----------
    path : Path
        Bag directory (or .mcap file).
    controller : str or None
        ``iifc`` / ``smc``: from metadata custom_data, else the bag dir layout
        ``<run>/<controller>/bag``.
    series : dict[str, Series]
        By table topic name (relative, ``/clock`` absolute). Decoded topics have fields:
        ``imu``: q_wxyz (N,4), omega (N,3) rad/s; ``ground_truth/odometry`` (``run.truth``): q_wxyz
        (N,4), omega (N,3) rad/s, the plant's true state; ``rotors/thrust_cmd``: thrust (N,4) N;
        ``rotors/state``: thrust (N,4) N, speed (N,4) rad/s; ``fault/lambda``: lam (N,4);
        ``control/attitude_error``: e_q_wxyz (N,4); ``control/omega_error``: omega_tilde (N,3);
        ``control/sliding_surface``: s (N,3); ``control/torque_cmd``: tau (N,3) N m;
        ``observer/lambda_hat``: lambda_hat (N,4); ``observer/omega_error``: e_omega (N,3);
        ``observer/scaling``: r (N,); ``observer/fault_torque``: fault_torque (N,3) N m.
    counts, types : dict
        Message count and ROS type per recorded topic (table name when it is one).
    fault_schedule : str or None
        JSON of the last ``fault/schedule`` message (``FaultSchedule.to_json()``).
    diagnostics : list
        Last ``diagnostics`` / ``fault/state`` messages as plain dicts (per hardware id).
    complete : bool
        False when read from a bag without summary (recorder killed).
    """

    path: Path
    controller: str | None
    series: dict
    counts: dict
    types: dict
    fault_schedule: str | None = None
    diagnostics: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    complete: bool = True

    def __getitem__(self, topic: str) -> Series:
        return self.series.get(topic) or _empty(topic)

    # convenient names
    imu = property(lambda self: self['imu'])
    truth = property(lambda self: self['ground_truth/odometry'])
    thrust_cmd = property(lambda self: self['rotors/thrust_cmd'])
    rotors = property(lambda self: self['rotors/state'])
    fault_lambda = property(lambda self: self['fault/lambda'])
    attitude_error = property(lambda self: self['control/attitude_error'])
    omega_tilde = property(lambda self: self['control/omega_error'])
    sliding_surface = property(lambda self: self['control/sliding_surface'])
    torque_cmd = property(lambda self: self['control/torque_cmd'])
    lambda_hat = property(lambda self: self['observer/lambda_hat'])
    e_omega = property(lambda self: self['observer/omega_error'])
    scaling = property(lambda self: self['observer/scaling'])
    fault_torque = property(lambda self: self['observer/fault_torque'])

    @property
    def fault_entries(self) -> list[dict]:
        if not self.fault_schedule:
            return []
        doc = json.loads(self.fault_schedule)
        return list(doc.get('faults', []) if isinstance(doc, dict) else doc)

    @property
    def fault_times(self) -> list[float]:
        """Sorted distinct onset times [s] of the scheduled faults (pattern != 'none')."""
        return sorted(
            {float(e['start']) for e in self.fault_entries if e.get('pattern', 'none') != 'none'}
        )

    @property
    def transition_times(self) -> list[float]:
        """All distinct entry start times [s] (as ``FaultSchedule.transition_times``)."""
        return sorted({float(e['start']) for e in self.fault_entries})

    @property
    def run_info(self) -> dict | None:
        """The run's configuration the launcher stored in the bag (scenario, every node's effective
        parameters, seed, code version), or None for a bag without it."""
        return decode_run_info(custom_data(self.metadata))

    @property
    def hosts(self) -> dict | None:
        """Where its nodes ran: ``{'mode': 'local' | 'split', 'sides': {process: side}, ...}``
        (``--hosts split``: also namespaces, interfaces, addresses), None for a bag without it."""
        return decode_hosts(custom_data(self.metadata))

    @property
    def t_end(self) -> float:
        ends = [s.t[-1] for s in self.series.values() if len(s.t)]
        return float(max(ends)) if ends else 0.0


# -- reading
# -----------------------------------------------------------------------------------------
def _controller_from_path(path: Path) -> str | None:
    p = path if path.is_dir() else path.parent
    registered = registry.names()
    for cand in (p.name, p.parent.name):
        if cand in registered:
            return cand
    return None


def bag_dir_and_mcap(path: Path) -> tuple[Path, Path | None]:
    path = Path(path)
    if path.is_file():
        return path.parent, path
    mcaps = sorted(path.glob('*.mcap'))
    return path, (mcaps[0] if mcaps else None)


def _diag_to_dicts(m) -> list[dict]:
    out = []
    for st in m.status:
        out.append(
            {
                'name': st.name,
                'hardware_id': st.hardware_id,
                'level': int(st.level),
                'message': st.message,
                'values': {kv.key: kv.value for kv in st.values},
            }
        )
    return out


class _Accumulator:
    """Collects raw messages by topic while a bag is read; decodes at the end."""

    def __init__(self, namespace: str, fast: bool = True):
        self.namespace = namespace
        self.fast = fast
        self.raws: dict[str, list] = {}
        self.log_ns: dict[str, list] = {}
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.schedule: str | None = None
        self.diag_last: dict[tuple, dict] = {}
        self._names: dict[str, str] = {}

    def add(self, topic: str, msgtype: str, log_ns: int, raw) -> None:
        name = self._names.get(topic)
        if name is None:
            name = self._names[topic] = relative(topic, self.namespace)
        self.counts[name] = self.counts.get(name, 0) + 1
        self.types[name] = msgtype
        if name in DECODED_TOPICS:
            self.raws.setdefault(name, []).append(raw)
            self.log_ns.setdefault(name, []).append(log_ns)
        elif name == 'fault/schedule':
            self.schedule = deserialize_lenient(jazzy_typestore(), raw, msgtype).data
        elif name in ('diagnostics', 'fault/state'):
            self.raws.setdefault(name, [None])[0] = raw  # keep the last one per topic
            m = (
                deserialize_lenient(jazzy_typestore(), raw, msgtype)
                if msgtype.endswith('DiagnosticArray')
                else None
            )
            if m is not None:
                for d in _diag_to_dicts(m):
                    self.diag_last[(name, d['hardware_id'], d['name'])] = dict(d, topic=name)

    def _name(self, topic: str) -> str:
        name = self._names.get(topic)
        if name is None:
            name = self._names[topic] = relative(topic, self.namespace)
        return name

    def decoded(self, topic: str) -> bool:
        return self._name(topic) in DECODED_TOPICS

    def note(self, topic: str, msgtype: str) -> None:
        """A topic seen (its place in ``counts`` and ``types``), before its messages are added."""
        name = self._name(topic)
        self.counts.setdefault(name, 0)
        self.types[name] = msgtype

    def add_many(self, topic: str, msgtype: str, log_ns: list, raws: list) -> None:
        """Messages of one decoded topic, in order (what :meth:`add` does for each)."""
        name = self._name(topic)
        self.counts[name] = self.counts.get(name, 0) + len(raws)
        self.types[name] = msgtype
        self.raws.setdefault(name, []).extend(raws)
        self.log_ns.setdefault(name, []).extend(log_ns)

    def series(self) -> dict[str, Series]:
        out = {}
        for name in DECODED_TOPICS:
            raws = self.raws.get(name)
            if not raws:
                continue
            gen = decode_topic(self.types[name], raws, fast=self.fast)
            t = sec_from_ns(gen['stamp'])
            log_t = sec_from_ns(np.asarray(self.log_ns[name], dtype=np.int64))
            fields = named_fields(gen, name)
            fields['ns'] = gen['stamp']  # the stamps as integer nanoseconds
            order = np.argsort(t, kind='stable')
            if np.any(order != np.arange(len(t))):
                t, log_t = t[order], log_t[order]
                fields = {k: v[order] for k, v in fields.items()}
            out[name] = Series(name, t, log_t, fields)
        return out


def sequence_gaps(metadata: dict) -> dict:
    """``{topic: n}`` of the topics whose publisher sequence numbers had gaps (messages lost before
    the recorder), from a bag's ``metadata.yaml`` information (topics with several publishers are
    not countable and not in it); {} if none, or if the bag does not say."""
    return decode_sequence_gaps(custom_data(metadata))


def bag_sequence_gaps(bag_dir) -> dict:
    """:func:`sequence_gaps` of the bag in ``bag_dir`` (its metadata.yaml only; no message is
    read)."""
    return sequence_gaps(read_metadata(Path(bag_dir)))


def read_metadata(bag_dir: Path) -> dict:
    meta = bag_dir / 'metadata.yaml'
    if not meta.exists():
        return {}
    from ruamel.yaml import YAML

    doc = YAML(typ='safe').load(meta.read_text())
    return (doc or {}).get('rosbag2_bagfile_information', {}) or {}


_MCAP_MAGIC = b'\x89MCAP0\r\n'


class _NotPlainMcap(Exception):
    """The file uses something _load_mcap_chunks does not read (the caller uses rosbags
    instead)."""


# MCAP record layouts (little endian): the record head (opcode, length), a Message's head
_MCAP_U16, _MCAP_U32, _MCAP_U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MCAP_RECORD_HEAD = struct.Struct('<BQ')
_MCAP_MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time


def _load_mcap_chunks(mcap_path: Path, acc: _Accumulator) -> None:
    """Every message of a complete MCAP file into ``acc``, reading its chunk records directly
    (zstd or uncompressed): the messages of one topic in file order, which is the recorder's
    write order (the order AnyReader gives them, which merges topics by log time; the loader
    sorts by stamp anyway), faster than AnyReader's message iterator on a long bag. Raises
    _NotPlainMcap for anything else (another compression, an unexpected record)."""
    data = mcap_path.read_bytes()
    if data[:8] != _MCAP_MAGIC:
        raise _NotPlainMcap('no MCAP magic')
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}  # id -> (topic, schema name)
    per_channel: dict[int, tuple[list, list]] = {}  # id -> (log times [ns], raws)
    _read_mcap_records(data, True, schemas, channels, per_channel)
    if set(per_channel) - set(channels):
        raise _NotPlainMcap('a message on an unknown channel')
    _add_in_reader_order(channels, per_channel, acc)


def _mcap_string(buf, p: int) -> tuple[str, int]:
    """The length-prefixed string at ``p`` of an MCAP record, and the offset after it."""
    n = _MCAP_U32.unpack_from(buf, p)[0]
    return bytes(buf[p + 4 : p + 4 + n]).decode(), p + 4 + n


def _mcap_chunk_records(buf, c: int) -> bytes:
    """The records of the Chunk record whose fields start at ``c``, decompressed (zstd or
    none)."""
    q = c + 24 + 4  # start, end, uncompressed size, crc
    size = _MCAP_U64.unpack_from(buf, c + 16)[0]
    compression, q = _mcap_string(buf, q)
    n = _MCAP_U64.unpack_from(buf, q)[0]
    data = buf[q + 8 : q + 8 + n]
    if compression == 'zstd':
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression != '':
        raise _NotPlainMcap(f'chunk compression {compression!r}')
    return data


def _read_mcap_records(buf, top: bool, schemas: dict, channels: dict, per_channel: dict) -> bool:
    """Read the records of ``buf`` (``top``: the whole file, between its magics; else a chunk's
    records) into ``schemas``, ``channels`` and, per channel, the messages' log times and views of
    their CDR bytes in file order. False when it stopped at DataEnd (the summary follows)."""
    # the loop runs once per message of the bag: what it uses is bound to locals
    head, msg_head = _MCAP_RECORD_HEAD, _MCAP_MESSAGE_HEAD
    mv = memoryview(buf)
    p, end = (8, len(buf) - 8) if top else (0, len(buf))
    while p < end:
        op, ln = head.unpack_from(buf, p)
        c = p + 9
        if op == 0x05:  # Message
            ch, _seq, log_ns, _pub = msg_head.unpack_from(buf, c)
            lists = per_channel.get(ch)
            if lists is None:
                lists = per_channel[ch] = ([], [])
            lists[0].append(log_ns)
            lists[1].append(mv[c + 22 : c + ln])
        elif op == 0x06:  # Chunk
            _read_mcap_records(_mcap_chunk_records(buf, c), False, schemas, channels, per_channel)
        elif op == 0x03:  # Schema
            sid = _MCAP_U16.unpack_from(buf, c)[0]
            schemas[sid], _ = _mcap_string(buf, c + 2)
        elif op == 0x04:  # Channel
            cid, sid = _MCAP_U16.unpack_from(buf, c)[0], _MCAP_U16.unpack_from(buf, c + 2)[0]
            topic, _ = _mcap_string(buf, c + 4)
            channels[cid] = (topic, schemas.get(sid, ''))
        elif op == 0x0F:  # DataEnd: the summary follows
            return False
        elif op == 0x00 or op > 0x10:
            raise _NotPlainMcap(f'record opcode {op:#x}')
        p = c + ln
    return True


def _add_in_reader_order(channels: dict, per_channel: dict, acc: _Accumulator) -> None:
    """The messages into ``acc`` in the order AnyReader gives: topics by their first message's
    log time, and the few messages that are not decoded as arrays (schedule, diagnostics: the
    last one per key is kept) merged by log time."""
    firsts = sorted(per_channel, key=lambda ch: per_channel[ch][0][0])
    rest = []
    for ch in firsts:
        topic, msgtype = channels[ch]
        logs, raws = per_channel[ch]
        if acc.decoded(topic):
            acc.add_many(topic, msgtype, logs, raws)
        else:
            acc.note(topic, msgtype)
            rest.extend((t, i, topic, msgtype, raw) for i, (t, raw) in enumerate(zip(logs, raws)))
    for t, _i, topic, msgtype, raw in sorted(rest, key=lambda m: (m[0], m[1])):
        acc.add(topic, msgtype, t, raw)


def _load_anyreader(bag_dir: Path, acc: _Accumulator) -> None:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag_dir]) as reader:
        for conn, log_ns, raw in reader.messages():
            acc.add(conn.topic, conn.msgtype, log_ns, raw)


def iter_mcap_tolerant(mcap_path: Path, decode: bool = True):
    """Yield (topic, msgtype, log_time_ns, decoded msg or None, raw bytes) from an MCAP file,
    reading linearly and stopping quietly at a truncated tail (file of a killed recorder).

    Returns (via StopIteration value) nothing; check :func:`mcap_is_complete` for the footer.
    """
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, object] = {}
    with open(mcap_path, 'rb') as fh:
        reader = NonSeekingReader(fh)
        it = reader.iter_messages(log_time_order=False)
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, OSError):
                return  # truncated record at the end: everything before it was yielded
            msgtype = schema.name if schema is not None else ''
            msg = None
            if decode and schema is not None:
                dec = decoders.get(schema.id)
                if dec is None:
                    dec = factory.decoder_for(channel.message_encoding, schema)
                    decoders[schema.id] = dec
                msg = dec(message.data)
            yield channel.topic, msgtype, message.log_time, msg, message.data


def mcap_is_complete(mcap_path: Path) -> bool:
    """True if the MCAP file ends with a footer and magic (closed properly)."""
    with open(mcap_path, 'rb') as fh:
        fh.seek(0, 2)
        size = fh.tell()
        if size < 8 + 29:
            return False
        fh.seek(size - 8)
        return fh.read(8) == b'\x89MCAP0\r\n'


def _load_mcap(mcap_path: Path, acc: _Accumulator) -> None:
    for topic, msgtype, log_ns, _msg, raw in iter_mcap_tolerant(mcap_path, decode=False):
        acc.add(topic, msgtype, log_ns, raw)


def load_run(
    bag_path, namespace: str | None = None, fast: bool = True, reader: str = 'chunks'
) -> Run:
    """Load a recorded run into numpy arrays by topic (see :class:`Run`).

    ``reader``: ``'chunks'`` reads a complete bag's MCAP chunks directly (falls back to rosbags for
    what it does not read), ``'anyreader'`` through rosbags' AnyReader (the reference).

    ``bag_path``: a rosbag2 directory, or an ``.mcap`` file. ``namespace``: the run's namespace
    (default: from the bag's custom data, else inferred from the ``imu`` topic).
    ``fast=False`` decodes every message with rosbags (the reference for the numpy fast path).
    """
    bag_dir, mcap_path = bag_dir_and_mcap(Path(bag_path))
    meta = read_metadata(bag_dir)
    custom = custom_data(meta)
    if namespace is None:
        namespace = decode_namespace(custom)
    complete = bool(meta) and mcap_path is not None and mcap_is_complete(mcap_path)
    if namespace is None:
        namespace = infer_namespace(meta, mcap_path)
    acc = _Accumulator(namespace or '', fast=fast)
    if complete and reader == 'chunks':
        try:
            _load_mcap_chunks(mcap_path, acc)
        except _NotPlainMcap:
            acc = _Accumulator(namespace or '', fast=fast)
            _load_anyreader(bag_dir, acc)
    elif complete:
        _load_anyreader(bag_dir, acc)
    elif mcap_path is not None:
        _load_mcap(mcap_path, acc)
    else:
        raise FileNotFoundError(f'{bag_path}: no .mcap file found')
    controller = decode_controller(custom) or _controller_from_path(bag_dir)
    return Run(
        path=bag_dir,
        controller=controller or None,
        series=acc.series(),
        counts=acc.counts,
        types=acc.types,
        fault_schedule=acc.schedule,
        diagnostics=list(acc.diag_last.values()),
        metadata=meta,
        complete=complete,
    )


def infer_namespace(meta: dict, mcap_path: Path | None) -> str:
    names = [t['topic_metadata']['name'] for t in meta.get('topics_with_message_count', [])]
    if not names and mcap_path is not None:
        for topic, *_ in iter_mcap_tolerant(mcap_path, decode=False):
            names.append(topic)
            if topic.endswith('/imu'):
                break
    for n in names:
        if n.endswith('/imu'):
            return n[: -len('/imu')] or ''
    return ''

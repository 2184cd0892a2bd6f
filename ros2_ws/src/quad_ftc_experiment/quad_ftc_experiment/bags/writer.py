"""Writing rosbag2 bags: :class:`BagWriter` (the one writer of the recorder, the repair and the
tests) and :func:`write_bag` from rclpy messages (tests and tools).

A bag is what ``ros2 bag record -s mcap`` of Jazzy leaves: a directory with one MCAP file of the
``ros2`` profile (zstd chunks, ``ros2msg`` schemas with the message definitions of the Jazzy
typestore, channels with their ``offered_qos_profiles`` and ``topic_type_hash``, the bag's metadata
in a ``rosbag2`` metadata record) and a ``metadata.yaml`` of rosbag2 version 9. rosbags' AnyReader,
mcap's readers, ``ros2 bag info`` and :mod:`quad_ftc_experiment.bags.reader` read it.

The MCAP goes through mcap's public ``Writer``, whose ``flush`` closes the open chunk and pushes
the file to the OS: what was flushed survives ``kill -9`` of the writing process, readable by
mcap's linear reader and :func:`quad_ftc_experiment.bags.repair.repair_bag`.
"""

from __future__ import annotations

from io import StringIO
from pathlib import Path

from quad_ftc_common.topics import TOPIC_TYPES, relative
from quad_ftc_experiment.bags.cdr import jazzy_typestore
from quad_ftc_experiment.bags.run_info import NAMESPACE_KEY, encode_namespace

ROSBAG2_VERSION = 9
ROS_DISTRO = 'jazzy'  # the typestore the definitions and hashes come from
CHUNK_SIZE = 2**20  # bytes of messages after which a chunk is closed
MAX_TIME_NS = 2**63 - 1
_IDL_PREFIX = '=' * 80 + '\nIDL: '  # how a typestore marks an IDL definition

# rmw's QoS enum values -> the names rosbag2 writes for them in offered_qos_profiles
_HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
_RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
_DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
_LIVELINESS = (
    'system_default',
    'automatic',
    'manual_by_node',
    'manual_by_topic',
    'unknown',
    'best_available',
)
_RMW_INFINITE = {'sec': 2147483647, 'nsec': 4294967295}  # rmw's infinite duration, as rosbag2


def _policy_name(names: tuple, value) -> str:
    try:
        index = int(value)
    except (TypeError, ValueError):
        return 'unknown'
    return names[index] if 0 <= index < len(names) else 'unknown'


def _qos_duration(ns: int) -> dict:
    if ns <= 0:
        return {'sec': 0, 'nsec': 0}
    if ns >= 2**31 * 10**9:
        return dict(_RMW_INFINITE)
    return {'sec': ns // 10**9, 'nsec': ns % 10**9}


def offered_qos_dict(profile) -> dict:
    """One entry of rosbag2's ``offered_qos_profiles`` (version 9) from an rclpy ``QoSProfile``."""
    return {
        'history': _policy_name(_HISTORY, profile.history),
        'depth': int(profile.depth),
        'reliability': _policy_name(_RELIABILITY, profile.reliability),
        'durability': _policy_name(_DURABILITY, profile.durability),
        'deadline': _qos_duration(profile.deadline.nanoseconds),
        'lifespan': _qos_duration(profile.lifespan.nanoseconds),
        'liveliness': _policy_name(_LIVELINESS, profile.liveliness),
        'liveliness_lease_duration': _qos_duration(profile.liveliness_lease_duration.nanoseconds),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def _yaml_text(doc) -> str:
    """YAML as rosbag2's metadata has it (block style); ruamel, which rosbags' reader uses too."""
    from ruamel.yaml import YAML

    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump(doc, out)
    return out.getvalue()


class BagWriter:
    """A rosbag2 bag directory being written (see the module's description).

    ``path``: the bag directory to create (it must not exist; its MCAP file is
    ``<path>/<name>.mcap``). ``compress``: zstd chunks. The bag is complete only after
    :meth:`close`; :meth:`flush` makes what was written so far survive a killed process.
    """

    def __init__(self, path, compress: bool = True, chunk_size: int = CHUNK_SIZE):
        from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

        self.path = Path(path)
        self.path.mkdir(mode=0o755, parents=True)  # FileExistsError: never overwrite a bag
        self.mcap_path = self.path / f'{self.path.name}.mcap'
        self._file = self.mcap_path.open('xb')
        self._mcap = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD if compress else CompressionType.NONE,
        )
        self._mcap.start(profile='ros2', library=f'quad_ftc_experiment; {LIBRARY_IDENTIFIER}')
        # mcap's own add_message(channel_id, log_time, data, publish_time): a caller that writes
        # a batch through it (the recorder) counts it with count_added
        self.add_message = self._mcap.add_message
        self.typestore = jazzy_typestore()
        self.custom_data: dict[str, str] = {}
        self._schemas: dict[str, tuple[int, str]] = {}  # msgtype -> (schema id, RIHS01 hash)
        self._topics: list[dict] = []  # topic_metadata, by channel id - 1
        self._counts: list[int] = [0]  # messages by channel id (0: none)
        self._start_ns = MAX_TIME_NS
        self._end_ns = 0
        self._open = True

    def set_custom_data(self, key: str, value: str) -> None:
        """One ``custom_data`` entry of ``metadata.yaml`` (written at :meth:`close`)."""
        if not isinstance(value, str):
            raise TypeError(f'custom_data {key!r}: {value!r} is not a string')
        self.custom_data[key] = value

    def _schema(self, msgtype: str) -> tuple[int, str]:
        known = self._schemas.get(msgtype)
        if known is None:
            msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            encoding = 'ros2idl' if msgdef.startswith(_IDL_PREFIX) else 'ros2msg'
            schema_id = self._mcap.register_schema(msgtype, encoding, msgdef.encode())
            known = self._schemas[msgtype] = (schema_id, self.typestore.hash_rihs01(msgtype))
        return known

    def add_connection(self, topic: str, msgtype: str, offered_qos_profiles=()) -> int:
        """A channel for ``topic`` of ``msgtype`` (e.g. ``sensor_msgs/msg/Imu``), with the QoS
        profiles its publishers offered (:func:`offered_qos_dict` entries). Returns its id."""
        schema_id, type_hash = self._schema(msgtype)
        qos = [dict(p) for p in offered_qos_profiles]
        channel_id = self._mcap.register_channel(
            topic,
            'cdr',
            schema_id,
            {'offered_qos_profiles': _yaml_text(qos).strip(), 'topic_type_hash': type_hash},
        )
        self._topics.append(
            {
                'name': topic,
                'type': msgtype,
                'serialization_format': 'cdr',
                'offered_qos_profiles': qos,
                'type_description_hash': type_hash,
            }
        )
        self._counts.append(0)
        if channel_id != len(self._topics):  # write() counts by id: mcap numbers them 1, 2, ...
            raise RuntimeError(f'mcap gave channel id {channel_id} to channel {len(self._topics)}')
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, data) -> None:
        """One message: its CDR bytes, logged at ``log_time_ns`` (also its publish time)."""
        self.add_message(channel_id, log_time_ns, data, log_time_ns)
        self.count_added(channel_id, 1, log_time_ns, log_time_ns)

    def count_added(self, channel_id: int, n: int, first_ns: int, last_ns: int) -> None:
        """``n`` messages of ``channel_id`` written through :attr:`add_message`, their log times
        within [``first_ns``, ``last_ns``] (for ``metadata.yaml``'s counts and times)."""
        self._counts[channel_id] += n
        if first_ns < self._start_ns:
            self._start_ns = first_ns
        if last_ns > self._end_ns:
            self._end_ns = last_ns

    def flush(self) -> None:
        """Close the open chunk and push everything written to the OS."""
        self._mcap.flush()

    @property
    def message_count(self) -> int:
        return sum(self._counts)

    def counts(self) -> dict[str, int]:
        """Messages written by topic, in the order the topics were added."""
        return {t['name']: n for t, n in zip(self._topics, self._counts[1:])}

    def metadata(self) -> dict:
        """The bag's ``rosbag2_bagfile_information`` as it stands (what :meth:`close` writes)."""
        count = self.message_count
        duration = {'nanoseconds': max(0, self._end_ns - self._start_ns)}
        start = {'nanoseconds_since_epoch': self._start_ns}
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'relative_file_paths': [self.mcap_path.name],
            'duration': duration,
            'starting_time': start,
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': topic, 'message_count': n}
                for topic, n in zip(self._topics, self._counts[1:])
            ],
            'compression_format': '',  # chunk compression is the storage's, not the bag's
            'compression_mode': '',
            'files': [
                {
                    'path': self.mcap_path.name,
                    'starting_time': start,
                    'duration': duration,
                    'message_count': count,
                }
            ],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP (last chunk, ``rosbag2`` metadata record, summary, footer) and write
        ``metadata.yaml``. Idempotent."""
        if not self._open:
            return
        self._open = False
        info = self.metadata()
        try:
            self._mcap.flush()
            self._mcap.add_metadata(
                'rosbag2',
                {'serialized_metadata': _yaml_text(info).strip(), 'ROS_DISTRO': ROS_DISTRO},
            )
            self._mcap.finish()
        finally:  # what was written stays readable if the summary fails
            self._file.close()
        staged = self.path / 'metadata.yaml.tmp'
        staged.write_text(_yaml_text({'rosbag2_bagfile_information': info}), 'utf8')
        staged.replace(self.path / 'metadata.yaml')

    def abort(self) -> None:
        """Close the file as it is, without summary or ``metadata.yaml`` (an error path)."""
        if self._open:
            self._open = False
            self._file.close()


def write_bag(
    path, messages, namespace: str = '', compress: bool = True, custom_data: dict | None = None
) -> dict[str, int]:
    """Write a bag from ``(topic, log_time_ns, rclpy_message)`` tuples (test helper).

    ``topic`` is a table name (relative names resolve under ``namespace``) or any full name, whose
    type is then taken from the table; serialisation uses rclpy (needs the ROS message packages).
    """
    from rclpy.serialization import serialize_message

    from quad_ftc_common.topics import resolve

    writer = BagWriter(path, compress=compress)
    writer.set_custom_data(NAMESPACE_KEY, encode_namespace(namespace))
    for key, value in (custom_data or {}).items():
        writer.set_custom_data(key, str(value))
    channels: dict[str, tuple[int, str]] = {}
    counts: dict[str, int] = {}
    try:
        for topic, log_ns, msg in messages:
            full = resolve(topic, namespace)
            if full not in channels:
                msgtype = TOPIC_TYPES.get(relative(full, namespace)) or _type_of(msg)
                channels[full] = (writer.add_connection(full, msgtype), msgtype)
            channel_id, msgtype = channels[full]
            writer.write(
                channel_id,
                int(log_ns),
                canonical_cdr(serialize_message(msg), msgtype, writer.typestore),
            )
            counts[full] = counts.get(full, 0) + 1
    finally:
        writer.close()
    return counts


def canonical_cdr(raw: bytes, msgtype: str, typestore) -> bytes:
    """Exact-length CDR of a message serialised by ``rclpy.serialization.serialize_message``.

    rclpy's buffer can be longer than the message (e.g. JointState with names: 92 bytes for an
    84-byte message, the tail uninitialised); DDS sends only the message, so recorded bags are
    exact, but rosbags rejects the padded form ("CDR message size mismatch"). Decode leniently
    and re-encode with rosbags.
    """
    msgdef = typestore.get_msgdef(msgtype)
    little = bool(raw[1])
    func = msgdef.deserialize_cdr_le if little else msgdef.deserialize_cdr_be
    msg, _pos = func(raw[4:], 0, msgdef.cls, typestore)
    return bytes(typestore.serialize_cdr(msg, msgtype, little_endian=little))


def _type_of(msg) -> str:
    mod = type(msg).__module__.split('.')  # e.g. sensor_msgs.msg._imu
    return f'{mod[0]}/msg/{type(msg).__name__}'

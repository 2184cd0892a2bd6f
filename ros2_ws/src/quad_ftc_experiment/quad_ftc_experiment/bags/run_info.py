"""The rig's entries in a bag's ``metadata.yaml`` ``custom_data``: every key, and how each value is
written and read back.

The recorder (and the bag writers of the tests and of :mod:`quad_ftc_experiment.bags.repair`) write
them; :mod:`quad_ftc_experiment.bags.reader`, the analysis and the player read them. rosbag2 keeps
``custom_data`` as a mapping of strings to strings, so every value is text here. No rclpy needed.
"""

from __future__ import annotations

import ast
import base64
import json
import zlib

PREFIX = 'quad_ftc.'

# The run's configuration (scenario, every node's effective parameters, seed, code version).
RUN_INFO_KEY = PREFIX + 'run_info'
RUN_INFO_ENCODING_KEY = PREFIX + 'run_info_encoding'
# JSON, zlib-compressed and base64-encoded: the metadata writer (ruamel) folds long double-quoted
# strings and can break a line inside an escape sequence, which changes the text read back
RUN_INFO_ENCODING = 'json+zlib+base64'
# Fields of the run's configuration also stored as keys of their own, readable at a glance.
GLANCE_FIELDS = ('scenario', 'variant', 'seed', 'code_version')

# Where the nodes ran (JSON, the run configuration's ``hosts``): ``mode`` local | split, ``sides``
# {process: local | plant | controller}; for split hosts also the namespaces, interfaces,
# addresses and transport (quad_ftc_experiment.host.netns.hosts_record).
HOSTS_KEY = PREFIX + 'hosts'
NAMESPACE_KEY = PREFIX + 'namespace'  # the run's namespace, absolute ('/' for none)
CONTROLLER_KEY = PREFIX + 'controller'  # iifc | smc ('' when not given)
MODE_KEY = PREFIX + 'mode'  # lockstep | realtime ('' when not given)
LOG_TIME_KEY = PREFIX + 'log_time'  # the clock of the log times: sim | wall
# By table topic name (the Python literal of a dict): messages missing in each topic's publisher
# sequence numbers (topics with several publishers are left out: their numbers interleave), the
# QoS each subscription got, and the first sequence number received.
SEQUENCE_GAPS_KEY = PREFIX + 'sequence_gaps'
SUBSCRIPTION_QOS_KEY = PREFIX + 'subscription_qos'
FIRST_SEQUENCE_NUMBERS_KEY = PREFIX + 'first_sequence_numbers'
REPAIRED_FROM_KEY = PREFIX + 'repaired_from'  # the killed recorder's MCAP file a repair read

LOG_TIME_SIM, LOG_TIME_WALL = 'sim', 'wall'


def glance_key(name: str) -> str:
    """The key of one of :data:`GLANCE_FIELDS`."""
    return PREFIX + name


def custom_data(metadata: dict | None) -> dict:
    """The ``custom_data`` of a bag's ``rosbag2_bagfile_information`` ({} if it has none)."""
    return (metadata or {}).get('custom_data') or {}


# -- the run's configuration --------------------------------------------------------------------
def encode_run_info(info: dict) -> str:
    """``info`` as the text stored under :data:`RUN_INFO_KEY` (:data:`RUN_INFO_ENCODING`)."""
    text = json.dumps(info, sort_keys=True).encode()
    return base64.b64encode(zlib.compress(text, 9)).decode('ascii')


def run_info_entries(info: dict) -> dict[str, str]:
    """The custom data of a run's configuration: the encoded whole, its encoding, and the
    :data:`GLANCE_FIELDS` as text (``'None'`` for a missing one); :data:`HOSTS_KEY` too when
    ``info`` says where the nodes ran."""
    entries = {RUN_INFO_KEY: encode_run_info(info), RUN_INFO_ENCODING_KEY: RUN_INFO_ENCODING}
    for name in GLANCE_FIELDS:
        entries[glance_key(name)] = str(info.get(name))
    if info.get('hosts') is not None:
        entries[HOSTS_KEY] = json.dumps(info['hosts'], sort_keys=True)
    return entries


def decode_run_info(custom: dict) -> dict | None:
    """The run's configuration from a bag's custom data, or None when it has none. A value without
    the encoding key is plain JSON."""
    text = custom.get(RUN_INFO_KEY)
    if not text:
        return None
    if custom.get(RUN_INFO_ENCODING_KEY) == RUN_INFO_ENCODING:
        text = zlib.decompress(base64.b64decode(text)).decode()
    return json.loads(text)


def decode_hosts(custom: dict) -> dict | None:
    """Where the run's nodes ran (what :data:`HOSTS_KEY` holds, else the run configuration's
    ``hosts``), or None when the bag does not say (bags from before split hosts: all local)."""
    text = custom.get(HOSTS_KEY)
    if text:
        return json.loads(text)
    info = decode_run_info(custom)
    return None if info is None else info.get('hosts')


# -- namespace and controller ---------------------------------------------------------------------
def encode_namespace(namespace: str) -> str:
    """A namespace as stored: absolute, ``'/'`` for none (what ``Node.get_namespace`` returns)."""
    return '/' + namespace.strip('/') if namespace else '/'


def decode_namespace(custom: dict) -> str | None:
    """The run's namespace, or None when the bag does not say."""
    return custom.get(NAMESPACE_KEY)


def decode_controller(custom: dict) -> str | None:
    """The run's controller, or None when the bag does not say."""
    return custom.get(CONTROLLER_KEY) or None


# -- values by topic ---------------------------------------------------------------------------
def encode_by_topic(values: dict) -> str:
    """``{table topic name: number or text}`` as stored (a Python literal, in the dict's order)."""
    return repr(values)


def decode_by_topic(text: str | None) -> dict:
    """What :func:`encode_by_topic` stored; {} for no text or text that is not a dict literal."""
    try:
        values = ast.literal_eval(text) if text else {}
    except (ValueError, SyntaxError):
        return {}
    return values if isinstance(values, dict) else {}


def decode_sequence_gaps(custom: dict) -> dict[str, int]:
    """``{topic: n}`` of the topics whose publisher sequence numbers had gaps (``n`` messages lost
    before the recorder); {} when none had, or when the bag does not say."""
    gaps = decode_by_topic(custom.get(SEQUENCE_GAPS_KEY))
    return {name: int(n) for name, n in gaps.items() if n}

"""A Fast DDS XML profile for the rig's processes: reliable writers repair lost samples quickly.

Why: a reliable Fast DDS reader delivers in order, so one sample lost in transport (shared-memory
port or UDP buffer full while the receiver is descheduled on a loaded 2-core machine) holds back
everything after it until the writer re-sends it, and the writer only learns of the loss from the
reader's ACKNACK, which answers the writer's HEARTBEAT; Fast DDS's default heartbeat period is
3 s, so a topic can stay frozen for seconds with its writer still matched and no gap visible
(measurements: docs/performance.md, "Fast DDS heartbeat"). A writer whose history (KEEP_LAST
depth) is shorter than the repair delay turns that freeze into a real gap, and one that exits
before the repair loses its tail: a short heartbeat shortens both windows.

Use: set ``FASTRTPS_DEFAULT_PROFILES_FILE`` (and ``FASTDDS_DEFAULT_PROFILES_FILE``, the newer
name) to :func:`write_profile`'s file in the environment of every node before it starts. The
profile only sets writer timing; rmw_fastrtps still applies the ROS QoS (reliability, history,
depth, durability) of each publisher on top. A profile file the user already set is kept.

Split hosts (:mod:`quad_ftc_experiment.host.netns`): each side's profile also makes its
participants use one UDPv4 transport bound to the side's veth address (an interface whitelist)
and turns Fast DDS's builtin transports off, so no shared-memory transport exists between the two
sides (nor with anything else) and every sample crosses the veth pair. That profile replaces one
the user set: a profile without it would let the sides talk through shared memory.
"""

from __future__ import annotations

import os
from pathlib import Path
import tempfile

HEARTBEAT_PERIOD_NS = 50_000_000  # 50 ms (Fast DDS default: 3 s)
ENV_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

PROFILE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- quad-ftc-hils: reliable writers send a heartbeat every {period_ms:g} ms (Fast DDS default
     3 s), so a sample lost in transport is re-sent within that time.
     See quad_ftc_experiment/host/fastdds_profile.py. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
{transport}  <data_writer profile_name="quad_ftc_hils_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>{sec}</sec>
        <nanosec>{nanosec}</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


TRANSPORT_ID = 'quad_ftc_hils_udpv4'
# split hosts: one UDPv4 transport on the side's veth address, Fast DDS's builtin transports
# (shared memory and UDPv4 on every interface) off
TRANSPORT_XML = """  <!-- split hosts: UDPv4 on {address} only, builtin transports off -->
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>{transport_id}</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>{address}</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="quad_ftc_hils_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>{transport_id}</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
"""


def profile_text(
    heartbeat_period_ns: int = HEARTBEAT_PERIOD_NS, interface_address: str | None = None
) -> str:
    """The profile; with ``interface_address`` (split hosts) the participants' only transport is
    UDPv4 on that address."""
    if heartbeat_period_ns <= 0:
        raise ValueError(f'heartbeat period must be > 0 ns, got {heartbeat_period_ns}')
    transport = (
        ''
        if interface_address is None
        else TRANSPORT_XML.format(address=interface_address, transport_id=TRANSPORT_ID)
    )
    return PROFILE_XML.format(
        period_ms=heartbeat_period_ns / 1e6,
        sec=heartbeat_period_ns // 1_000_000_000,
        nanosec=heartbeat_period_ns % 1_000_000_000,
        transport=transport,
    )


def write_profile(
    path=None, heartbeat_period_ns: int = HEARTBEAT_PERIOD_NS, interface_address: str | None = None
) -> Path:
    """Write the profile to ``path`` (default: a new temporary file); return its path."""
    if path is None:
        fd, name = tempfile.mkstemp(prefix='quad_ftc_hils_fastdds_', suffix='.xml')
        os.close(fd)
        path = name
    path = Path(path)
    path.write_text(profile_text(heartbeat_period_ns, interface_address))
    return path


def user_profile(environ=None) -> str | None:
    """The profile file already configured in ``environ`` (default os.environ), if any."""
    env = os.environ if environ is None else environ
    for var in ENV_VARS:
        if env.get(var):
            return env[var]
    return None


def apply(environ=None, path=None, interface_address: str | None = None) -> str:
    """Make ``environ`` (default: this process's, before ``rclpy.init``) use the profile, unless
    a profile is already configured; with ``interface_address`` (split hosts) the profile is
    always written and replaces the user's. Returns the profile file in effect."""
    env = os.environ if environ is None else environ
    existing = user_profile(env)
    if existing and interface_address is None:
        return existing
    p = str(write_profile(path, interface_address=interface_address))
    for var in ENV_VARS:
        env[var] = p
    return p

"""Split hosts: the plant's side and the controller's side of a run in two network namespaces
joined by a veth pair, so that DDS crosses a real network interface (``--hosts split``).

Topology of one run (``pid``: the launcher's, ``D``: the run's ROS domain id)::

    netns qfh-<pid>-d<D>-plant            netns qfh-<pid>-d<D>-ctl
      lo (up)                               lo (up)
      qfp<D>-<pid> 169.254.S.A/30  <-veth->  qfc<D>-<pid> 169.254.S.A+1/30
      route 224.0.0.0/4 dev qfp..           route 224.0.0.0/4 dev qfc..

The two namespaces hold nothing but their loopback and their end of the pair, so DDS discovery
(multicast, through the multicast route) and user traffic can reach no other interface of the
machine; the link-local /30 is a function of the domain id (:func:`subnet_for`), so concurrent
runs (``--jobs N``, each on a domain of its own) have distinct addresses as well as namespaces.
Processes enter a side with ``setns(2)`` between fork and exec (:func:`enter`), so the node is
the child itself (its process group, its signals) with no wrapper in between.

:func:`split_topology` makes the topology and removes it on the way out, whatever ends the run
(normal end, a failure, Ctrl-C or SIGTERM, which the launcher's commands turn into an exception:
:mod:`quad_ftc_experiment.host.processes`). Deleting a namespace also destroys its veth end, and
with it the pair. A launcher killed by SIGKILL cannot remove its namespaces: its nodes die with it
(``PR_SET_PDEATHSIG``), and the next split launcher removes every ``qfh-<pid>-...`` namespace whose
``pid`` no longer runs (:func:`remove_stale`), killing what is left in it first.

Needs CAP_NET_ADMIN (links, addresses, routes) and CAP_SYS_ADMIN (``ip netns add`` mounts the
namespace under /run/netns; ``setns``): :func:`missing_capabilities`.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
import os
import re
import signal
import subprocess

PLANT_SIDE, CONTROLLER_SIDE = 'plant', 'controller'
LOCAL_SIDE = 'local'  # every node on one host (``--hosts local``)
# which side each process of a split run runs on; the recorder stays with the plant, and so does
# the link node (a HIL rig's link emulator sits with the simulator: its hop to the controller is
# the veth)
SIDE_OF = {
    'recorder': PLANT_SIDE,
    'injector': PLANT_SIDE,
    'link': PLANT_SIDE,
    'plant': PLANT_SIDE,
    'controller': CONTROLLER_SIDE,
}
PREFIX = 'qfh'
NAME_RE = re.compile(rf'^{PREFIX}-(\d+)-d(\d+)-(plant|ctl)$')
MULTICAST_ROUTE = '224.0.0.0/4'
PREFIX_LEN = 30
NETNS_DIR = '/run/netns'
# capability bits (linux/capability.h)
CAPABILITIES = {'CAP_NET_ADMIN': 12, 'CAP_SYS_ADMIN': 21}
ENV_FORCE_MISSING = 'QUAD_FTC_NETNS_NO_CAPS'  # set (non-empty): act as if both were missing
IP_TIMEOUT_S = 10.0
_CLONE_NEWNET = 0x40000000

try:  # loaded before any fork: the child only makes one foreign call (see enter)
    import ctypes

    _LIBC = ctypes.CDLL(None, use_errno=True)
except OSError:  # pragma: no cover - not Linux/glibc
    _LIBC = None


class TopologyError(RuntimeError):
    """An ``ip`` command failed; the message names it and what it printed."""


@dataclass(frozen=True)
class SplitTopology:
    """The names and addresses of one run's two sides."""

    domain_id: int
    launcher_pid: int

    @property
    def namespaces(self) -> dict[str, str]:
        base = f'{PREFIX}-{self.launcher_pid}-d{self.domain_id}'
        return {PLANT_SIDE: f'{base}-plant', CONTROLLER_SIDE: f'{base}-ctl'}

    @property
    def interfaces(self) -> dict[str, str]:
        # IFNAMSIZ: at most 15 characters (3 + 3 + 1 + 7 for a 7-digit pid)
        tail = f'{self.domain_id}-{self.launcher_pid}'
        return {PLANT_SIDE: f'qfp{tail}', CONTROLLER_SIDE: f'qfc{tail}'}

    @property
    def addresses(self) -> dict[str, str]:
        """Each side's address (without the prefix length)."""
        plant, controller = subnet_for(self.domain_id)
        return {PLANT_SIDE: plant, CONTROLLER_SIDE: controller}

    def to_dict(self) -> dict:
        """What run_info records of it."""
        return {
            'namespaces': self.namespaces,
            'interfaces': self.interfaces,
            'addresses': {s: f'{a}/{PREFIX_LEN}' for s, a in self.addresses.items()},
        }


def subnet_for(domain_id: int) -> tuple[str, str]:
    """The two host addresses of the run's link-local /30: 64 subnets per third octet from
    169.254.1.0 (169.254.0.0/24 and 169.254.255.0/24 are reserved, RFC 3927), one per domain id
    (0..232, the DDS port scheme's range)."""
    if not 0 <= domain_id <= 232:
        raise ValueError(f'ROS domain id {domain_id} outside 0..232')
    third, fourth = 1 + domain_id // 64, (domain_id % 64) * 4
    return f'169.254.{third}.{fourth + 1}', f'169.254.{third}.{fourth + 2}'


TRANSPORT = "Fast DDS UDPv4 on the side's veth address only (builtin transports off)"


def hosts_record(topo: SplitTopology | None, names) -> dict:
    """What ``run_info`` records under ``hosts``: the mode, the side each process of ``names`` ran
    on, and for split hosts the topology and the transport."""
    if topo is None:
        return {'mode': 'local', 'sides': {name: LOCAL_SIDE for name in names}}
    return {
        'mode': 'split',
        'sides': {name: SIDE_OF[name] for name in names},
        **topo.to_dict(),
        'transport': TRANSPORT,
    }


# ----- capability -----------------------------------------------------------------------------
def missing_capabilities(status_path: str = '/proc/self/status') -> list[str]:
    """The capabilities a split run needs that this process lacks in its effective set."""
    if os.environ.get(ENV_FORCE_MISSING):
        return sorted(CAPABILITIES)
    try:
        with open(status_path) as f:
            line = next(ln for ln in f if ln.startswith('CapEff:'))
        effective = int(line.split()[1], 16)
    except (OSError, StopIteration, ValueError, IndexError):
        return sorted(CAPABILITIES)
    return sorted(name for name, bit in CAPABILITIES.items() if not effective >> bit & 1)


# ----- ip -------------------------------------------------------------------------------------
def why_not_possible() -> str | None:
    """None when this process can make the split topology, else why not (one phrase: the
    capabilities it lacks, or the missing ip command)."""
    import shutil

    missing = missing_capabilities()
    if missing:
        return f'needs root or {" and ".join(missing)} (network namespaces and a veth pair)'
    if shutil.which('ip') is None:
        return 'needs the ip command (iproute2)'
    return None


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """``ip ARGS`` (iproute2); a TopologyError naming the command when it fails and ``check``."""
    cmd = ['ip', *args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise TopologyError(f'{" ".join(cmd)}: {exc}') from None
    if check and proc.returncode != 0:
        raise TopologyError(f'{" ".join(cmd)}: {(proc.stderr or proc.stdout).strip()}')
    return proc


def namespace_names() -> list[str]:
    """The names ``ip netns list`` shows (its lines may carry an ``(id: N)`` suffix)."""
    out = ip('netns', 'list', check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def create(topo: SplitTopology) -> None:
    """Both namespaces, the veth pair with an end in each, addresses, links up, multicast route."""
    ns, ifs, addrs = topo.namespaces, topo.interfaces, topo.addresses
    for side in (PLANT_SIDE, CONTROLLER_SIDE):
        ip('netns', 'add', ns[side])
    ip(
        'link', 'add', ifs[PLANT_SIDE], 'netns', ns[PLANT_SIDE], 'type', 'veth',
        'peer', 'name', ifs[CONTROLLER_SIDE], 'netns', ns[CONTROLLER_SIDE],
    )  # fmt: skip
    for side in (PLANT_SIDE, CONTROLLER_SIDE):
        ip('-n', ns[side], 'link', 'set', 'lo', 'up')
        ip('-n', ns[side], 'addr', 'add', f'{addrs[side]}/{PREFIX_LEN}', 'dev', ifs[side])
        ip('-n', ns[side], 'link', 'set', ifs[side], 'up')
        # DDS discovery is multicast (SPDP, 239.255.0.1): a namespace with no default route
        # needs a route for it, on the veth
        ip('-n', ns[side], 'route', 'add', MULTICAST_ROUTE, 'dev', ifs[side])


def remove_namespace(name: str) -> None:
    """Kill what still runs in namespace ``name`` (nothing, after a run's stop), then delete it;
    its veth end, and so the pair, goes with it. Quiet when it does not exist."""
    if name not in namespace_names():
        return
    for pid in ip('netns', 'pids', name, check=False).stdout.split():
        with contextlib.suppress(OSError, ValueError):
            os.kill(int(pid), signal.SIGKILL)
    ip('netns', 'del', name, check=False)


def remove(topo: SplitTopology) -> None:
    for name in topo.namespaces.values():
        remove_namespace(name)


def remove_stale() -> list[str]:
    """Delete the namespaces of split launchers that no longer run (killed by SIGKILL): names
    ``qfh-<pid>-d<domain>-...`` whose ``pid`` is gone. Returns the names removed."""
    removed = []
    for name in namespace_names():
        match = NAME_RE.match(name)
        if match is None or _pid_alive(int(match.group(1))):
            continue
        remove_namespace(name)
        removed.append(name)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def split_topology(domain_id: int, launcher_pid: int | None = None):
    """The run's :class:`SplitTopology`, made on entry (after :func:`remove_stale`) and removed
    on exit, however the block ends; a TopologyError if it cannot be made (half of it removed)."""
    topo = SplitTopology(domain_id, os.getpid() if launcher_pid is None else launcher_pid)
    try:
        remove_stale()
        remove(topo)  # a namespace of this very name left by a failed removal
        create(topo)
        yield topo
    finally:
        remove(topo)


# ----- entering a side ------------------------------------------------------------------------
def open_namespace(name: str) -> int:
    """A file descriptor of namespace ``name`` (close-on-exec), for :func:`enter`."""
    return os.open(os.path.join(NETNS_DIR, name), os.O_RDONLY | os.O_CLOEXEC)


def enter(fd: int) -> None:
    """In a child before exec: move into the network namespace ``fd`` refers to. A failure is an
    OSError, which ``subprocess`` raises in the parent (the node never starts): a node must not
    run on the launcher's network by mistake."""
    if _LIBC is None:
        raise OSError('setns: no libc')
    if _LIBC.setns(fd, _CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f'setns: {os.strerror(err)}')

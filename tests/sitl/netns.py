"""A private network namespace (``ip netns``) holding SITL autopilots and their clients.

Why: ArduCopter SITL listens on TCP 5760 + 10 * instance on all interfaces, PX4 on fixed UDP
ports (14540 + N, 14580 + N, 18570 + N, ...): two fleets on one loopback would clash, and
anything on the network could reach them. Inside a namespace of its own, with only ``lo``
up, nothing outside can reach them and each test module may use instance 0 again.

How the processes are bounded (CONTRIBUTING.md "Tests"):

- ``spawn`` runs ``ip netns exec NAME setpriv --pdeathsig KILL -- CMD``. Both ``ip netns
  exec`` and ``setpriv`` exec, so the PID we hold IS the command's (``test_harness.py``
  checks it): killing it kills the command, not a wrapper. ``--pdeathsig KILL`` kills it
  if the pytest worker thread that started it dies (a hard crash skips every finaliser).
- every child has a watchdog (``tests.helpers.Child``), the namespace has one more
  (``lifetime``) that closes it whole;
- ``close()`` SIGKILLs every PID the kernel lists in the namespace (``ip netns pids``), not
  only the ones we started, reaps our children, then deletes the namespace;
- a namespace left by a crashed run (its owner PID, in the name, is gone) is killed and
  deleted by the next ``NetNamespace()``.

PX4 also keeps a UNIX socket and a lock file at ``/tmp/px4-sock-N`` and ``/tmp/px4_lock-N``
for instance N, shared by every PX4 on the machine whatever its network namespace (a second
PX4 instance 0 steals the first one's socket). ``spawn(..., private_tmp=DIR, keep=[...])``
gives the command a private mount namespace whose ``/tmp`` is ``DIR``, with the ``keep``
directories (the working directory, the runtime) mounted back at their own paths.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import signal
import subprocess
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

import psutil

from tests.helpers import PYTHON, REPO, Child, wait_until

__all__ = [
    "NAME_PREFIX",
    "NetNamespaceError",
    "netns_unavailable",
    "reap_stale",
    "NetNamespace",
    "port_bound",
    "private_tmp_prefix",
]

#: Every namespace this harness makes is called ``NAME_PREFIX-<owner pid>-<n>``.
NAME_PREFIX = "shapeform-sitl"
_NAME = re.compile(rf"^{NAME_PREFIX}-(\d+)-(\d+)$")
_COUNTER = itertools.count()
_TMP = Path("/tmp")
# Runs in the private mount namespace: bind each kept directory into the new /tmp, then
# put the new /tmp over /tmp (recursively, with those binds) and exec the command.
_PRIVATE_TMP = (
    'set -e; p="$1"; shift; '
    'while [ "$1" != "--" ]; do mount --bind "$1" "$p/${1#/tmp/}"; shift; done; shift; '
    'mount --rbind "$p" /tmp; exec "$@"'
)


class NetNamespaceError(RuntimeError):
    """A namespace could not be made, entered or cleaned up."""


def netns_unavailable() -> str | None:
    """Why this machine cannot make network namespaces, or None if it can."""
    if os.geteuid() != 0:
        return f"ip netns needs root, running as uid {os.geteuid()}"
    for tool in ("ip", "setpriv", "unshare", "mount"):
        if shutil.which(tool) is None:
            return f"{tool!r} (iproute2 / util-linux) is not on PATH"
    return None


def _ip(*args: str, timeout: float = 20.0) -> str:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise NetNamespaceError(
            f"ip {' '.join(args)}: exit {proc.returncode}: {proc.stderr.strip()}"
        )
    return proc.stdout


def _netns_pids(name: str) -> list[int]:
    try:
        return [int(p) for p in _ip("netns", "pids", name).split()]
    except NetNamespaceError:
        return []  # already deleted


def _kill_pids(pids: Sequence[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _running(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def reap_stale() -> list[str]:
    """Kill and delete this harness's namespaces whose owner process is gone; their names."""
    reaped = []
    for line in _ip("netns", "list").splitlines():
        name = line.split(" ")[0]
        match = _NAME.match(name)
        if match is None or _running(int(match.group(1))):
            continue
        _kill_pids(_netns_pids(name))
        subprocess.run(["ip", "netns", "delete", name], capture_output=True, timeout=20)
        reaped.append(name)
    return reaped


def port_bound(pid: int, port: int, *, udp: bool = False) -> bool:
    """Whether a socket in ``pid``'s network namespace is bound to ``port`` (TCP: listening).

    Reads ``/proc/PID/net/tcp`` (or ``udp``), which shows the namespace of that process, so
    the test process need not enter it.
    """
    table = Path(f"/proc/{pid}/net/{'udp' if udp else 'tcp'}")
    try:
        rows = table.read_text().splitlines()[1:]
    except OSError:
        return False
    for row in rows:
        fields = row.split()
        local_port, state = int(fields[1].rsplit(":", 1)[1], 16), fields[3]
        if local_port == port and (udp or state == "0A"):  # 0A: TCP_LISTEN
            return True
    return False


class NetNamespace:
    """A network namespace ``shapeform-sitl-<pid>-<n>`` with ``lo`` up; ``close()`` ends it."""

    def __init__(self, *, lifetime: float = 1200.0) -> None:
        reason = netns_unavailable()
        if reason:
            raise NetNamespaceError(reason)
        reap_stale()
        self.name = f"{NAME_PREFIX}-{os.getpid()}-{next(_COUNTER)}"
        self.children: list[Child] = []
        self._lock = threading.Lock()
        self._closed = False
        _ip("netns", "add", self.name)
        try:
            _ip("-n", self.name, "link", "set", "lo", "up")
        except NetNamespaceError:
            subprocess.run(["ip", "netns", "delete", self.name], capture_output=True, timeout=20)
            raise
        self._watchdog = threading.Timer(lifetime, self.close)
        self._watchdog.daemon = True
        self._watchdog.start()

    def __enter__(self) -> NetNamespace:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"NetNamespace({self.name!r}, {'closed' if self._closed else 'open'})"

    @property
    def closed(self) -> bool:
        return self._closed

    def exec_prefix(self) -> list[str]:
        """``ip netns exec NAME setpriv --pdeathsig KILL --``: put it before any command."""
        return ["ip", "netns", "exec", self.name, "setpriv", "--pdeathsig", "KILL", "--"]

    def spawn(
        self,
        cmd: Sequence[str],
        *,
        timeout: float,
        cwd: str | os.PathLike[str] | None = None,
        env: Mapping[str, str] | None = None,
        log: Path | None = None,
        private_tmp: Path | None = None,
        keep: Sequence[Path] = (),
    ) -> Child:
        """Start ``cmd`` inside the namespace, killed by PID after ``timeout`` s at most.

        stdout and stderr go to the Child's line lists, or both to the file ``log``.
        ``private_tmp``: run in a private mount namespace whose /tmp is that directory,
        with the directories ``keep`` (those under /tmp) visible at their own paths.
        """
        if self._closed:
            raise NetNamespaceError(f"{self.name} is closed; cannot start {cmd[0]}")
        full = [*self.exec_prefix(), *private_tmp_prefix(private_tmp, keep), *cmd]
        out = open(log, "ab") if log is not None else None  # noqa: SIM115 (closed below)
        try:
            proc = subprocess.Popen(
                full,
                stdin=subprocess.DEVNULL,
                stdout=out if out is not None else subprocess.PIPE,
                stderr=subprocess.STDOUT if out is not None else subprocess.PIPE,
                text=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                cwd=cwd or REPO,
                start_new_session=True,
            )
        finally:
            if out is not None:
                out.close()  # the child has its own descriptor
        child = Child(proc, timeout=timeout)
        with self._lock:
            self.children.append(child)
        return child

    def run(
        self,
        cmd: Sequence[str],
        *,
        timeout: float = 60.0,
        check: bool = True,
        env: Mapping[str, str] | None = None,
    ) -> subprocess.CompletedProcess[str]:
        """Run a short command inside the namespace; its output is captured as text."""
        proc = subprocess.run(
            [*self.exec_prefix(), *cmd],
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**os.environ, **(env or {})},
            cwd=REPO,
        )
        if check and proc.returncode != 0:
            raise NetNamespaceError(
                f"{self.name}: {' '.join(cmd)}: exit {proc.returncode}; "
                f"stdout {proc.stdout[-2000:]!r}; stderr {proc.stderr[-2000:]!r}"
            )
        return proc

    def free_port(self) -> int:
        """A TCP port on 127.0.0.1 inside the namespace that was free a moment ago."""
        probe = (
            "import socket; s = socket.socket(); s.bind(('127.0.0.1', 0)); "
            "print(s.getsockname()[1])"
        )
        return int(self.run([PYTHON, "-c", probe], timeout=30).stdout)

    def pids(self) -> list[int]:
        """Every process the kernel has in this namespace (ours or not)."""
        return _netns_pids(self.name)

    def close(self, *, timeout: float = 20.0) -> None:
        """SIGKILL every PID in the namespace, reap our children, delete the namespace."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._watchdog.cancel()

        def emptied() -> bool:
            _kill_pids(self.pids())
            for child in self.children:
                child.close()  # waits for the exit code: no zombie left behind
            return not self.pids()

        try:
            wait_until(emptied, timeout=timeout, interval=0.1, what=f"{self.name} to empty")
        finally:
            subprocess.run(["ip", "netns", "delete", self.name], capture_output=True, timeout=20)

    def exists(self) -> bool:
        """Whether ``ip netns list`` still shows this namespace."""
        return any(line.split(" ")[0] == self.name for line in _ip("netns", "list").splitlines())


def private_tmp_prefix(private_tmp: Path | None, keep: Sequence[Path]) -> list[str]:
    """The ``unshare -m`` prefix that gives a command its own /tmp (see the module doc)."""
    if private_tmp is None:
        return []
    private_tmp.mkdir(parents=True, exist_ok=True)
    kept = sorted(
        {Path(k).resolve() for k in keep if Path(k).resolve().is_relative_to(_TMP)},
        key=lambda p: len(p.parts),
    )
    for path in kept:
        (private_tmp / path.relative_to(_TMP)).mkdir(parents=True, exist_ok=True)
    return [
        "unshare",
        "--mount",
        "--propagation",
        "private",
        "sh",
        "-c",
        _PRIVATE_TMP,
        "sh",
        str(private_tmp.resolve()),
        *map(str, kept),
        "--",
    ]

"""Resource isolation per student sandbox: one cgroup each (memory, pids, CPU weight, CPU time).

Per-process limits (``RLIMIT_AS``, ``RLIMIT_NPROC``) let a submission
multiply them (each forked child gets the full address space), miss what no
process owns (tmpfs pages and inodes: a symlink needs no ``write()``), and
wall-clock deadlines let one student's spinning processes eat another
student's time. So every sandbox gets a cgroup of its own,
``labkit-<grader pid>-<random>``, created below the grader's own cgroup in
each hierarchy (so whatever limits the grader itself runs under still hold)
with

* a memory limit (:attr:`GroupLimits.memory_bytes`): every process of the
  sandbox together, and the pages *and inodes* of its tmpfs mounts, which
  the kernel charges to the cgroup of the process that made them (measured
  here, cgroup v1 on Linux 6.18: a sandbox making empty symlinks in its
  ``/dev/shm`` is OOM-killed at the group's limit, 64 MiB in the test);
* a process limit (``pids.max``, threads included);
* the same CPU weight for every sandbox (``cpu.shares`` 1024 / ``cpu.weight``
  100), so two students grading side by side share the CPU equally however
  many processes either starts;
* its CPU time (``cpuacct.usage`` / ``cpu.stat``), which the supervisor
  reads for the CPU-time deadlines of calls and cells.

The sandbox's processes are in it before any of them runs: bwrap is started
through ``/bin/sh -c 'echo $$ > .../cgroup.procs; ...; exec bwrap ...'``
(:meth:`SandboxGroup.wrap`), so bwrap and everything it forks inherit the
group. :meth:`SandboxGroup.close` kills whatever is left in the group
(``cgroup.kill`` on v2; SIGKILL to each listed pid on v1, where the PID
namespace has normally taken them already) and removes it. Groups of a
grader that died (its pid, in the name, is gone) are removed when the next
grader starts (:func:`clean_stale`), so a crash leaks nothing for long.

Which hierarchy: cgroup v2 where its ``memory``, ``pids`` and ``cpu``
controllers are enabled for the grader's own cgroup's children
(``cgroup.subtree_control``) and it is writable; else cgroup v1 where the
``memory``, ``pids``, ``cpu`` and ``cpuacct`` hierarchies are mounted and
the grader's cgroup in each is writable (the grading machines: root,
v1 controllers at ``/sys/fs/cgroup/{memory,pids,cpu,cpuacct}``, a cgroup2
mount with no controllers); else none. :func:`support` says which, and why
not; without a group the sandbox keeps its per-process limits and
wall-clock deadlines only, and that degradation is recorded in every result
file (``isolation``), noted in the feedback and printed by the grader.

Measured on the grading machine (2-core VM, Linux 6.18, cgroup v1, root;
``tests/test_autograder_isolation.py``, figures printed with ``-s``):

* empty symlinks in ``/dev/shm`` of a sandbox whose group has 96 MiB: the
  sandbox is OOM-killed, the group's peak memory stays at or below 96 MiB
  (before: ``/dev`` was a tmpfs of half the RAM, 12 GB here, with as many
  inodes); long symlinks stop at ``shm_mb`` with ENOSPC, ``/dev`` is EROFS;
* four children of 400 MiB (each under its own ``RLIMIT_AS``) in a 1 GiB
  sandbox: at most two hold their pages at once; the zoo's three of 1 GiB
  in a 2560 MiB sandbox: two (before: all three);
* 64 spinning processes in one sandbox beside one spinning process in
  another, 4 s: 1.95 s / 1.31 s, 2.53 s / 1.64 s, 3.42 s / 2.74 s of CPU in
  three runs while other sessions loaded the machine (without the groups
  the one would get 1/65 of what the 64 get);
* cost: starting a sandbox (to the fork server's ``ready``) 0.672 s with
  its group, 0.688 s without; closing it 0.016 s either way.

Standard library only (the supervisor's side; nothing of this is inside the sandbox).
"""

from __future__ import annotations

import errno
import functools
import os
import secrets
import signal
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["GroupLimits", "SandboxGroup", "Support", "clean_stale", "support"]

PREFIX = "labkit-"
#: The CPU weight of every sandbox (cgroup v2 scale; v1 ``cpu.shares`` = weight * 1024 / 100).
CPU_WEIGHT = 100
V1_CONTROLLERS = ("memory", "pids", "cpu", "cpuacct")
V2_CONTROLLERS = ("memory", "pids", "cpu")
#: Joins the cgroups named before ``--`` (its own pid, which ``exec`` keeps), then runs the rest.
_JOIN = ('while [ "$1" != -- ]; do echo $$ > "$1" || exit 125; shift; done; shift; '
         'exec "$@"')


@dataclass(frozen=True)
class GroupLimits:
    """Limits of one sandbox's cgroup.

    Attributes
    ----------
    memory_bytes : int
        Memory of all its processes and tmpfs pages and inodes together.
    pids : int
        Processes and threads at once.
    """

    memory_bytes: int
    pids: int


@dataclass(frozen=True)
class Support:
    """What this machine offers for sandbox cgroups.

    Attributes
    ----------
    version : str
        ``"v2"``, ``"v1"`` or ``""`` (none usable).
    parents : tuple of str
        Where the groups are made: one directory (v2), or one per distinct
        v1 hierarchy (``cpu`` and ``cpuacct`` may share one).
    cpu_file : str
        The file giving a group's CPU time, relative to its directory
        (under the parent holding it).
    problem : str
        Why there is no usable hierarchy (empty when there is one).
    """

    version: str
    parents: tuple[str, ...] = ()
    cpu_file: str = ""
    problem: str = ""

    @property
    def degraded(self) -> bool:
        """No cgroup per sandbox: per-process limits and wall-clock deadlines only."""
        return not self.version

    def describe(self) -> str:
        """One line for the result files and the grader's output."""
        if self.version:
            return f"cgroup {self.version} per sandbox (memory, pids, CPU weight, CPU time)"
        return (f"degraded: no cgroup per sandbox ({self.problem}): per-process limits and "
                "wall-clock deadlines only")


# --------------------------------------------------------------------------- detection


def _mounts() -> list[tuple[str, str, set[str]]]:
    """(mount point, type, options) of every cgroup / cgroup2 mount."""
    out = []
    try:
        text = Path("/proc/self/mounts").read_text(encoding="utf-8")
    except OSError:
        return []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 4 and parts[2] in ("cgroup", "cgroup2"):
            out.append((parts[1].replace("\\040", " "), parts[2], set(parts[3].split(","))))
    return out


def _own_paths() -> dict[str, str]:
    """The grader's cgroup per v1 controller, and under ``""`` its v2 one."""
    paths: dict[str, str] = {}
    try:
        text = Path("/proc/self/cgroup").read_text(encoding="utf-8")
    except OSError:
        return paths
    for line in text.splitlines():
        _, controllers, path = line.split(":", 2)
        for c in controllers.split(",") if controllers else [""]:
            paths[c] = path
    return paths


def _writable(path: str) -> bool:
    return os.path.isdir(path) and os.access(path, os.W_OK | os.X_OK)


def _v2(mounts: list[tuple[str, str, set[str]]], own: dict[str, str]) -> Support | str:
    found = [m for m, kind, _ in mounts if kind == "cgroup2"]
    if not found or "" not in own:
        return "no cgroup2 mount"
    parent = os.path.join(found[0], own[""].lstrip("/"))
    try:
        enabled = Path(parent, "cgroup.subtree_control").read_text(encoding="utf-8").split()
    except OSError:
        enabled = []
    missing = [c for c in V2_CONTROLLERS if c not in enabled]
    if missing:
        return f"cgroup2 at {found[0]}: {', '.join(missing)} not enabled for {parent}'s children"
    if not _writable(parent):
        return f"cgroup2 at {parent} is not writable"
    return Support("v2", (parent,), "cpu.stat")


def _v1(mounts: list[tuple[str, str, set[str]]], own: dict[str, str]) -> Support | str:
    parents: dict[str, str] = {}
    for controller in V1_CONTROLLERS:
        where = [m for m, kind, opts in mounts if kind == "cgroup" and controller in opts]
        if not where or controller not in own:
            return f"no cgroup v1 {controller} hierarchy"
        parent = os.path.join(where[0], own[controller].lstrip("/"))
        if not _writable(parent):
            return f"cgroup v1 {parent} is not writable"
        parents[controller] = os.path.realpath(parent)
    distinct = tuple(dict.fromkeys(parents.values()))
    cpu = os.path.relpath(os.path.join(parents["cpuacct"], "cpuacct.usage"), parents["cpuacct"])
    return Support("v1", distinct, cpu)


@functools.cache
def support() -> Support:
    """Detect (once per process) which cgroup hierarchy sandboxes get, and clean stale groups.

    ``$LABKIT_CGROUPS=none`` turns them off (to see the degraded mode).
    """
    if os.environ.get("LABKIT_CGROUPS", "") == "none":
        return Support("", problem="turned off by LABKIT_CGROUPS=none")
    mounts, own = _mounts(), _own_paths()
    v2 = _v2(mounts, own)
    if isinstance(v2, Support):
        found = v2
    else:
        v1 = _v1(mounts, own)
        found = v1 if isinstance(v1, Support) else Support("", problem=f"{v2}; {v1}")
    if found.version:
        clean_stale(found)
    return found


# --------------------------------------------------------------------------- one group


def _write(path: str, value: str) -> None:
    with open(path, "w", encoding="ascii") as fh:
        fh.write(value)


def _pids_in(directory: str) -> list[int]:
    try:
        text = Path(directory, "cgroup.procs").read_text(encoding="ascii")
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _remove(directories: tuple[str, ...], seconds: float = 10.0) -> bool:
    """Kill everything in the groups and remove them (retrying while the dying exit)."""
    deadline = time.monotonic() + seconds
    left = list(directories)
    pause = 0.001
    while left:
        for d in list(left):
            kill = os.path.join(d, "cgroup.kill")
            if os.path.exists(kill):
                try:
                    _write(kill, "1")
                except OSError:
                    pass
            for pid in _pids_in(d):
                try:
                    os.kill(pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
            try:
                os.rmdir(d)
            except FileNotFoundError:
                pass
            except OSError as err:
                if err.errno != errno.EBUSY:
                    raise
                continue
            left.remove(d)
        if left:
            if time.monotonic() > deadline:
                return False
            time.sleep(pause)
            pause = min(2 * pause, 0.05)
    return True


@dataclass(frozen=True)
class SandboxGroup:
    """One sandbox's cgroup (one directory per hierarchy).

    Attributes
    ----------
    name : str
        ``labkit-<grader pid>-<random>``.
    directories : tuple of str
        The group in each hierarchy.
    cpu_path : str
        The file giving its CPU time (``cpuacct.usage`` in ns, or v2's
        ``cpu.stat`` ``usage_usec``).
    version : str
        ``"v1"`` or ``"v2"``.
    """

    name: str
    directories: tuple[str, ...]
    cpu_path: str
    version: str

    @classmethod
    def create(cls, limits: GroupLimits, found: Support | None = None) -> SandboxGroup | None:
        """Make a group with these limits; None where cgroups are not usable (:func:`support`).

        Raises
        ------
        OSError
            If a usable hierarchy refuses the new group or its limits.
        """
        found = found or support()
        if found.degraded:
            return None
        name = f"{PREFIX}{os.getpid()}-{secrets.token_hex(6)}"
        dirs = tuple(os.path.join(p, name) for p in found.parents)
        made: list[str] = []
        try:
            for d in dirs:
                os.mkdir(d, 0o755)
                made.append(d)
                _limit(d, limits, found.version)
        except OSError:
            _remove(tuple(made))
            raise
        cpu_parent = next(d for d in dirs if os.path.exists(os.path.join(d, found.cpu_file)))
        return cls(name, dirs, os.path.join(cpu_parent, found.cpu_file), found.version)

    def wrap(self, argv: list[str]) -> list[str]:
        """``argv`` run by a shell that first joins this group (so all it forks is in it)."""
        procs = [os.path.join(d, "cgroup.procs") for d in self.directories]
        return ["/bin/sh", "-c", _JOIN, "labkit-join", *procs, "--", *argv]

    def cpu_seconds(self) -> float:
        """CPU time used by everything that ran in the group so far [s]."""
        try:
            text = Path(self.cpu_path).read_text(encoding="ascii")
        except OSError:
            return 0.0
        if self.version == "v1":
            return int(text.strip() or 0) / 1e9
        for line in text.splitlines():
            if line.startswith("usage_usec "):
                return int(line.split()[1]) / 1e6
        return 0.0

    def memory_peak(self) -> int:
        """The most memory the group has held at once [bytes] (0 if unknown)."""
        for d in self.directories:
            for name in ("memory.max_usage_in_bytes", "memory.peak"):
                try:
                    return int(Path(d, name).read_text(encoding="ascii").strip())
                except (OSError, ValueError):
                    continue
        return 0

    def pids(self) -> list[int]:
        """Pids (host namespace) of the processes in the group."""
        return sorted({p for d in self.directories for p in _pids_in(d)})

    def close(self) -> bool:
        """Kill everything left in the group and remove it; False if it could not be removed."""
        return _remove(self.directories)


def _limit(directory: str, limits: GroupLimits, version: str) -> None:
    """Write the limits of a new group (each hierarchy gets those of its controllers)."""
    files = os.listdir(directory)
    if version == "v2":
        _write(os.path.join(directory, "memory.max"), str(limits.memory_bytes))
        if "memory.swap.max" in files:
            _write(os.path.join(directory, "memory.swap.max"), "0")
        _write(os.path.join(directory, "pids.max"), str(limits.pids))
        _write(os.path.join(directory, "cpu.weight"), str(CPU_WEIGHT))
        return
    if "memory.limit_in_bytes" in files:
        _write(os.path.join(directory, "memory.limit_in_bytes"), str(limits.memory_bytes))
        if "memory.memsw.limit_in_bytes" in files:  # swap accounting: no swapping past it
            _write(os.path.join(directory, "memory.memsw.limit_in_bytes"),
                   str(limits.memory_bytes))
    if "pids.max" in files:
        _write(os.path.join(directory, "pids.max"), str(limits.pids))
    if "cpu.shares" in files:
        _write(os.path.join(directory, "cpu.shares"), str(CPU_WEIGHT * 1024 // 100))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(found: Support) -> list[str]:
    """Remove the groups of graders that are gone (their pid is in the name); returns them."""
    removed = []
    for parent in found.parents:
        try:
            names = os.listdir(parent)
        except OSError:
            continue
        for name in names:
            parts = name.split("-")
            if not name.startswith(PREFIX) or len(parts) != 3 or not parts[1].isdigit():
                continue
            if _alive(int(parts[1])):
                continue
            path = os.path.join(parent, name)
            if _remove((path,), seconds=2.0):
                removed.append(path)
    return removed

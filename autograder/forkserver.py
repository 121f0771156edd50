"""The grader's fork server client: one pre-imported process that forks the sandboxed workers.

Starting a worker from scratch costs over a second (numpy, every labkit
module, numba's cached kernels); forking it from a process that imported
all that once costs about 20 ms. The fork server itself
(:func:`autograder.worker.zygote_main`) never runs student code and never
sees known outputs; this module is its client side.

This module imports only the standard library (the wire format is imported
where it is used), so that ``python -m autograder grade`` can launch the
fork server first, before it imports numpy and the rest of the grader: the
fork server's own imports (about 1 s) then overlap all of the grader's
start-up. Launching sends nothing; :meth:`Zygote.begin` later sends the
modules the batch's notebooks import (the server imports its fixed set
before it reads them), and the first request waits for ``ready``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["STARTUP_SECONDS", "WorkerLost", "Zygote", "die_with_parent", "numba_cache_dir",
           "start_fork_server", "use_fork_server", "worker_env", "zygote"]

ROOT = Path(__file__).resolve().parents[1]
STARTUP_SECONDS = 60.0  # default bound on a fork server's (or a worker's) start [s]


class WorkerLost(Exception):
    """The worker stopped answering: it hung, died, flooded output or sent junk."""


def die_with_parent(parent: int) -> bool:
    """Have the kernel SIGKILL this process when ``parent`` (its parent's pid) ends (Linux).

    For the processes a grader leaves behind if it is killed outright
    (SIGKILL, no clean-up): its pool processes, and through the fork server,
    which ends with its client, the workers, whose student code might
    otherwise sleep or spin forever. Exits at once if ``parent`` has already
    gone. Call it after any change of uid, which clears the setting. Returns
    False where the kernel offers no such setting.
    """
    try:
        import ctypes  # imported already by numpy in the workers; no student code has run yet

        armed = ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):  # 1 = PR_SET_PDEATHSIG
        armed = False
    if os.getppid() != parent:
        os._exit(0)
    return armed


def numba_cache_dir() -> str:
    """A numba cache private to the grader (0700), so no stale or foreign cache is loaded."""
    path = Path(tempfile.gettempdir()) / f"labkit-autograder-numba-{os.geteuid()}"
    path.mkdir(mode=0o700, exist_ok=True)
    if path.is_symlink() or path.stat().st_uid != os.geteuid():
        return tempfile.mkdtemp(prefix="labkit-autograder-numba-")
    return str(path)


def worker_env(home: str) -> dict[str, str]:
    """The environment of the fork server and the workers (nothing of the grader's own)."""
    return {"PATH": "/usr/bin:/bin", "HOME": home, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1",
            "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
            "MPLCONFIGDIR": home, "PYTHONHASHSEED": "0", "LANG": "C.UTF-8",
            "NUMBA_CACHE_DIR": numba_cache_dir()}


class Zygote:
    """Client of a fork server (:func:`autograder.worker.zygote_main`): imports once, forks workers.

    :meth:`start` starts one without waiting for it (its first request waits
    for ``ready``, so the caller can prepare inputs meanwhile); the owner
    sends it what to import with :meth:`begin`, at once or later; with
    ``shared=True`` it also listens on a socket in a private directory, so
    the other supervisor processes of a batch :meth:`connect` to it instead of
    importing everything once more. A client whose request fails is
    ``broken`` and not used again (its stream may be out of step).
    """

    def __init__(self, sock: Any, proc: subprocess.Popen[bytes] | None = None,
                 cwd: str | None = None, address: str | None = None,
                 ready_by: float | None = None) -> None:
        self.sock = sock
        self.proc = proc
        self.cwd = cwd
        self.address = address
        self.ready_by = ready_by
        self.broken = False
        self.begun = proc is None  # a client that connected has nothing to send
        self.lock = threading.Lock()

    @classmethod
    def start(cls, python: str, seconds: float, *, shared: bool = False,
              preimport: list[str] | None = None) -> Zygote:
        """Start a fork server; ``seconds`` bounds the wait for its ``ready``.

        ``preimport``: as in :meth:`begin`, which is called now unless it is
        None (the owner then calls it later; the first request calls it with
        nothing if nobody did).
        """
        import socket

        cwd = tempfile.mkdtemp(prefix="labkit-zygote-")
        os.chmod(cwd, 0o755)  # the workers' working directory (they may run as nobody)
        sock, child = socket.socketpair()
        fds = [child.fileno()]
        listener, address = None, None
        if shared:  # in a 0700 directory: only the grader's uid can connect
            address = os.path.join(tempfile.mkdtemp(dir=cwd), "fork-server.sock")
            listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            listener.bind(address)
            listener.listen(64)
            fds.append(listener.fileno())
        code = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); "
                f"from autograder.worker import zygote_main; zygote_main(*{fds!r})")
        try:
            proc = subprocess.Popen(
                [python, "-I", "-c", code], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, pass_fds=fds, cwd=cwd, env=worker_env(cwd),
                start_new_session=True)
        except OSError:
            sock.close()
            shutil.rmtree(cwd, ignore_errors=True)
            raise
        finally:
            child.close()
            if listener is not None:
                listener.close()
        z = cls(sock, proc, cwd, address, time.monotonic() + seconds)
        if preimport is not None:
            try:
                z.begin(preimport)
            except OSError:
                z.close()
                raise
        return z

    def begin(self, preimport: list[str]) -> None:
        """Send the start message (once): modules to import before ``ready``.

        ``preimport``: allow-listed modules only (others are ignored), e.g.
        what the batch's notebooks import, so that no worker waits for them
        later. Raises OSError if the fork server is gone.
        """
        from autograder.protocol import write_message

        if not self.begun:
            self.begun = True
            write_message(self.sock.fileno(), {"op": "start", "preimport": list(preimport)})

    @classmethod
    def connect(cls, address: str) -> Zygote:
        """A client of the shared fork server listening at ``address``."""
        import socket

        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.connect(address)
        except OSError:
            sock.close()
            raise
        return cls(sock, address=address)

    def _wait_ready(self) -> None:
        from autograder.protocol import read_message

        self.begin([])
        if self.ready_by is not None:
            reply, _ = read_message(self.sock.fileno(), self.ready_by)
            self.ready_by = None
            if reply.get("ready") is not True:
                raise WorkerLost("the fork server did not start")

    def _ask(self, header: dict[str, Any], fds: list[int], seconds: float) -> dict[str, Any]:
        import socket

        from autograder.protocol import read_message, write_message

        with self.lock:
            if self.broken:
                raise WorkerLost("the fork server failed before")
            try:
                self._wait_ready()
                socket.send_fds(self.sock, [b"F"], fds)
                write_message(self.sock.fileno(), header)
                reply, _ = read_message(self.sock.fileno(), time.monotonic() + seconds)
            except BaseException:
                self.broken = True
                raise
        return reply

    def fork(self, fds: list[int], init: dict[str, Any]) -> int:
        """Fork a worker on the given (request, reply, output) pipe ends; returns its pid.

        The fork server first imports the modules and runs the warm-ups ``init``
        asks for (once: later workers inherit them).
        """
        header = {"op": "fork", "preimport": init.get("preimport", []),
                  "warmup": init.get("warmup", [])}
        pid = self._ask(header, fds, 120.0).get("pid")
        if not isinstance(pid, int) or pid <= 0:
            raise WorkerLost("the fork server did not fork")
        return pid

    def status(self, pid: int, seconds: float = 5.0) -> int | None:
        """Exit status of a worker it forked (None if still running after ``seconds``)."""
        deadline = time.monotonic() + seconds
        pause = 0.0005  # a killed worker is gone within a millisecond or two: ask again soon
        while True:
            reply = self._ask({"op": "status", "pid": pid}, [], 30.0)
            code = reply.get("status")
            if isinstance(code, int) or not reply.get("running") or time.monotonic() > deadline:
                return code if isinstance(code, int) else None
            time.sleep(pause)
            pause = min(2 * pause, 0.01)

    def alive(self) -> bool:
        """The fork server can still be asked (its process runs, no request of ours failed)."""
        return not self.broken and (self.proc is None or self.proc.poll() is None)

    def close(self) -> None:
        """Stop the fork server if this client started it, else disconnect."""
        if self.proc is not None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            self.proc.wait(timeout=10)
        self.sock.close()
        if self.cwd is not None:
            shutil.rmtree(self.cwd, ignore_errors=True)


_ZYGOTE: dict[str, Zygote | None] = {}


def _keep(python: str, z: Zygote | None) -> Zygote | None:
    old = _ZYGOTE.get(python)
    if old is not None and old is not z:
        old.close()
    _ZYGOTE[python] = z
    if z is not None:
        import atexit

        atexit.register(z.close)
    return z


def zygote(python: str, seconds: float) -> Zygote | None:
    """Return this process's fork server for ``python`` (started on first use), or None.

    ``seconds`` bounds the wait for a new one's ``ready``; None if it cannot run.
    """
    from autograder.protocol import ProtocolError, Timeout

    z = _ZYGOTE.get(python)
    if z is not None and z.alive():
        return z
    if python in _ZYGOTE and z is None:
        return None  # failed before: do not retry for every notebook
    try:
        z = Zygote.start(python, seconds)
    except OSError:
        return _keep(python, None)
    try:
        with z.lock:
            z._wait_ready()
    except (WorkerLost, OSError, Timeout, ProtocolError):
        z.close()
        z = None
    return _keep(python, z)


def start_fork_server(python: str, seconds: float = STARTUP_SECONDS, *, shared: bool = False,
                      preimport: list[str] | None = None) -> Zygote | None:
    """Start this process's fork server now, without waiting for it (None if it cannot start).

    Meant for the start of a batch: the fork server imports and warms up
    while the caller prepares inputs (:func:`autograder.supervisor.prepare`);
    ``shared=True`` lets the batch's other supervisor processes
    :func:`use_fork_server` it; ``preimport`` as in :meth:`Zygote.start`. A
    running one (shareable, if ``shared``) is kept, and ``preimport`` sent to
    it if it was started without.
    """
    z = _ZYGOTE.get(python)
    if z is not None and z.alive() and (z.address is not None or not shared):
        if preimport is not None:
            try:
                z.begin(preimport)
            except OSError:
                z.broken = True
        return z
    try:
        z = Zygote.start(python, seconds, shared=shared, preimport=preimport)
    except OSError:
        return None
    return _keep(python, z)


def use_fork_server(python: str, address: str) -> None:
    """Make the shared fork server at ``address`` this process's (a private one if it fails)."""
    try:
        _keep(python, Zygote.connect(address))
    except OSError:
        pass

"""The sandboxed worker: runs one submission notebook's code, and nothing else.

Started by the supervisor (:mod:`autograder.supervisor`) as
``python -I -c "...main(REQ_FD, RESP_FD)"`` with stdin on /dev/null and
stdout/stderr on a pipe the supervisor drains (and caps). It never sees the
known outputs: it receives inputs, returns plain arrays.

Start-up, in this order (why the order matters):

1. read the ``init`` message (limits, uid, modules to import);
2. import numpy and labkit (and the allow-listed modules the notebook's
   setup cell imports) *while still privileged*, and warm up numba kernels
   the inputs need, so nothing has to be read or compiled later;
3. guard labkit's reference implementations of graded functions
   (:mod:`autograder.guard`: a call from student code is refused and
   reported, labkit's own helpers may still use them);
4. drop to an unprivileged uid (``nobody``) when running as root, so that
   ``RLIMIT_NPROC`` bites and file permissions apply; a worker forked by
   the fork server then asks the kernel to kill it when the fork server
   ends (which it does when its supervisor goes, even killed outright);
5. set resource limits: address space, CPU time, processes, file size 0, no
   core dumps;
6. install an audit hook refusing subprocesses, fork, exec, signals to other
   processes, ctypes, sockets, file writes, and reading or listing any file
   under the denied roots (the repository: ``autograder/``, ``labkit/``
   sources, ``solutions/``; ``/proc`` of other processes) except the allowed
   ones (the Python installation);
7. say ``ready`` and serve ``exec`` / ``call`` requests until ``bye``.
"""

from __future__ import annotations

import builtins
import gc
import importlib
import linecache
import os
import resource
import signal
import sys
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

from autograder.forkserver import die_with_parent
from autograder.guard import GuardState, audit_rules, install_guards, labkit_snapshot
from autograder.protocol import ProtocolError, read_message, write_message
from labkit.checks.spec import run_call

# Third-party packages a cell may import; with the standard library (but not the modules
# below) they are imported before the sandbox closes, because the unprivileged uid may not
# be able to read the Python installation (here it lives under /root).
PREIMPORT_OK = frozenset({"numpy", "scipy", "cv2", "labkit", "matplotlib", "numba"})
PREIMPORT_NEVER = frozenset({"antigravity", "this", "webbrowser", "turtle", "tkinter",
                             "idlelib", "turtledemo", "ensurepip", "venv", "lib2to3", "pydoc",
                             "pdb", "code", "site", "sitecustomize", "usercustomize"})
# Lazily imported standard modules (encodings for open(), tracebacks, common student imports).
BASELINE = ("encodings.ascii", "encodings.latin_1", "encodings.utf_8", "encodings.idna",
            "locale", "_strptime", "traceback", "linecache", "tokenize", "inspect", "statistics",
            "heapq", "bisect", "random", "fractions", "decimal", "copy", "re", "string",
            "textwrap", "json", "numbers", "enum", "contextlib", "weakref", "pprint", "math",
            "cmath", "itertools", "functools", "collections", "collections.abc", "dataclasses",
            "typing", "time", "datetime", "operator", "warnings", "abc", "array", "struct",
            "numpy.linalg", "numpy.random", "numpy.fft", "numpy.polynomial", "numpy.testing")

BLOCKED_EVENTS = frozenset({
    "subprocess.Popen", "os.system", "os.exec", "os.posix_spawn", "os.spawn", "os.fork",
    "os.forkpty", "os.kill", "os.killpg", "signal.pthread_kill", "pty.spawn",
    "ctypes.dlopen", "ctypes.dlsym", "ctypes.cdata", "ctypes.call_function",
    "ctypes.addressof", "ctypes.PyObj_FromPtr", "ctypes.create_string_buffer",
    "socket.__new__", "socket.connect", "socket.bind", "socket.getaddrinfo",
    "os.remove", "os.rename", "os.rmdir", "os.mkdir", "os.symlink", "os.link",
    "os.chmod", "os.chown", "os.truncate", "os.utime", "os.putenv", "os.unsetenv",
    "shutil.rmtree", "shutil.copyfile", "shutil.move", "sys.addaudithook", "sys.setprofile",
    "os.chdir", "resource.setrlimit", "resource.prlimit", "os.setuid", "fcntl.ioctl",
    "winreg.OpenKey", "webbrowser.open",
})
BLOCKED_IMPORTS = frozenset({"ctypes", "_ctypes", "cffi", "multiprocessing", "subprocess",
                             "_posixsubprocess", "socket", "_socket", "pty"})
_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC


# --------------------------------------------------------------------------- start-up


def _labkit_modules() -> list[str]:
    """Every labkit module a graded function or its inputs may need (not the heavy UI ones)."""
    import pkgutil

    import labkit

    skip = ("labkit.plotting", "labkit.widgets", "labkit.demos", "labkit.cli", "labkit.bench",
            "labkit.bundle", "labkit.sim")
    names: list[str] = []
    todo = [(list(labkit.__path__), "labkit.")]
    while todo:  # pkgutil.walk_packages would import every package, skipped ones too
        path, prefix = todo.pop()
        for info in pkgutil.iter_modules(path, prefix):
            if info.name.startswith(skip) or ".__" in info.name:
                continue
            names.append(info.name)
            if info.ispkg:
                todo.append((list(importlib.import_module(info.name).__path__), info.name + "."))
    return sorted(names)


def _may_preimport(name: str) -> bool:
    top = name.split(".")[0]
    if top in BLOCKED_IMPORTS or top in PREIMPORT_NEVER:
        return False
    return top in PREIMPORT_OK or top in sys.stdlib_module_names


def _preimport(modules: list[str], warmup: list[str]) -> None:
    """Import what the cells may need while files can still be read."""
    for name in ["numpy", "labkit", *BASELINE, *_labkit_modules(), *modules]:
        if _may_preimport(name):
            try:
                importlib.import_module(name)
            except Exception:  # noqa: S110 - a bad import shows up when the cell runs
                pass
    for step in warmup:
        try:
            _WARMUPS[step]()
        except Exception:  # noqa: S110 - a failed warm-up shows up later as a failed call
            pass


def _warm_raycast() -> None:
    from labkit.grid import OccupancyGrid
    from labkit.raycast import Raycaster

    occ = np.zeros((8, 8), dtype=bool)
    occ[:, 7] = True
    Raycaster(OccupancyGrid.from_occupied(occ, 0.1), 1.0).cast([[0.2, 0.2, 0.0]], [0.0])


def _warm_resampling() -> None:
    """Numba kernels of labkit's resamplers (used by reference fills)."""
    from labkit import resampling as rs

    w = np.array([0.25, 0.25, 0.5])
    for method in rs.RESAMPLING_METHODS:
        rs.resample(w, np.random.default_rng(0), method)  # type: ignore[arg-type]
    rs.multinomial_resample(w, np.sort(np.random.default_rng(0).random(3)))


def _warm_sensor() -> None:
    """Numba kernels of labkit's beam and likelihood-field models."""
    from labkit.grid import OccupancyGrid
    from labkit.sensor import (
        BeamModelParams,
        DistanceField,
        LikelihoodFieldParams,
        likelihood_field_log_likelihood,
        scan_log_likelihood,
    )

    scan_log_likelihood(np.array([1.0, np.nan]), np.ones((2, 2)), BeamModelParams())
    grid = OccupancyGrid.from_occupied(np.eye(4, dtype=bool), 0.1)
    likelihood_field_log_likelihood(np.zeros((1, 3)), np.array([0.2]), np.array([0.0]),
                                    DistanceField(grid), LikelihoodFieldParams())


def _warm_field() -> None:
    from labkit.grid import OccupancyGrid
    from labkit.sensor import DistanceField

    DistanceField(OccupancyGrid.from_occupied(np.eye(4, dtype=bool), 0.1)).lookup(np.zeros((1, 2)))


_WARMUPS: dict[str, Callable[[], None]] = {
    "raycast": _warm_raycast, "resampling": _warm_resampling, "sensor": _warm_sensor,
    "field": _warm_field,
}


def _count_processes(uid: int) -> int:
    n = 0
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.stat(f"/proc/{entry}").st_uid == uid:
                    n += 1
            except OSError:
                pass
    return n


def _drop_privileges(uid: int, gid: int) -> None:
    if os.geteuid() != 0 or uid < 0:
        return
    os.setgroups([])
    os.setgid(gid)
    os.setuid(uid)


def _vm_size_bytes() -> int:
    with open("/proc/self/status", encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _set_limits(limits: dict[str, float]) -> None:
    def cap(which: int, value: int) -> None:
        soft, hard = resource.getrlimit(which)
        if hard != resource.RLIM_INFINITY:
            value = min(value, hard)
        resource.setrlimit(which, (value, value if hard == resource.RLIM_INFINITY else hard))

    cap(resource.RLIMIT_AS, _vm_size_bytes() + int(limits.get("memory_mb", 2048)) * 2**20)
    cpu = int(limits.get("cpu_seconds", 300))
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 5))
    nproc = _count_processes(os.getuid()) + int(limits.get("processes", 64))
    cap(resource.RLIMIT_NPROC, nproc)
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))


Hook = Callable[[str, tuple[Any, ...]], None]


def _audit_hook(denied: list[str], allowed: list[str],
                guard: Callable[[str, tuple[Any, ...]], str]) -> Hook:
    """The hook; a path is refused when it lies under ``denied`` but not under ``allowed``."""
    roots = tuple(os.path.realpath(r).rstrip("/") + "/" for r in [*denied, "/proc"])
    keep = tuple(os.path.realpath(r).rstrip("/") + "/" for r in [*allowed, f"/proc/{os.getpid()}"])

    def refused(path: Any) -> bool:
        if isinstance(path, int):
            return False
        try:
            p = os.path.realpath(os.fsdecode(path)) + "/"
        except Exception:
            return True
        return p.startswith(roots) and not p.startswith(keep)

    def hook(event: str, args: tuple[Any, ...]) -> None:
        if event in BLOCKED_EVENTS:
            msg = f"the grading sandbox does not allow {event}"
            raise PermissionError(msg)
        refusal = guard(event, args)
        if refusal:
            raise PermissionError(refusal)
        if event == "open":
            path, mode, flags = (args + (None, None, 0))[:3]
            writing = (isinstance(mode, str) and any(c in mode for c in "wax+")) or (
                isinstance(flags, int) and flags & _WRITE_FLAGS)
            if writing and not isinstance(path, int):
                msg = f"the grading sandbox does not allow writing files ({path!r})"
                raise PermissionError(msg)
            if refused(path):
                msg = f"the grading sandbox does not allow reading {path!r}"
                raise PermissionError(msg)
        elif event in ("os.listdir", "os.scandir", "glob.glob") and args and refused(args[0]):
            msg = f"the grading sandbox does not allow listing {args[0]!r}"
            raise PermissionError(msg)
        elif event == "import" and args and str(args[0]).split(".")[0] in BLOCKED_IMPORTS:
            msg = f"the grading sandbox does not allow importing {args[0]}"
            raise ImportError(msg)

    return hook


# --------------------------------------------------------------------------- requests


def _strip_magics(source: str) -> str:
    lines = source.splitlines()
    if lines and lines[0].lstrip().startswith("%%"):
        lines = lines[1:]
    out = []
    for line in lines:
        body = line.lstrip()
        if body.startswith(("%", "!")):
            out.append(line[: len(line) - len(body)] + "pass  # IPython magic removed")
        else:
            out.append(line)
    return "\n".join(out) + "\n"


def _error_reply(err: BaseException, prefix: str = "<cell") -> dict[str, Any]:
    where = ""
    try:
        for frame, lineno in traceback.walk_tb(err.__traceback__):
            fname = frame.f_code.co_filename
            if fname.startswith(prefix):
                where = f"line {lineno} of {fname.strip('<>')}, in {frame.f_code.co_name}"
    except BaseException:  # noqa: BLE001, S110 - the location is a nicety
        pass
    try:
        message = str(err)[:500]
    except BaseException:  # noqa: BLE001 - an exception whose __str__ fails
        message = "(message unavailable)"
    return {"ok": False, "error_type": type(err).__name__, "message": message,
            "mro": [c.__name__ for c in type(err).__mro__], "where": where}


def _exec_cell(ns: dict[str, Any], label: str, source: str) -> dict[str, Any]:
    filename = f"<cell {label}>"
    text = _strip_magics(source)
    linecache.cache[filename] = (len(text), None, text.splitlines(True), filename)
    try:
        exec(compile(text, filename, "exec"), ns)  # noqa: S102 - this is the sandbox
    except BaseException as err:  # noqa: BLE001 - SystemExit, KeyboardInterrupt too
        return _error_reply(err)
    return {"ok": True}


def _call(ns: dict[str, Any], name: str, spec: Any, arrays: list[Any],
          hits: set[str]) -> tuple[dict[str, Any], list[Any]]:
    hits.clear()
    func = ns.get(name)
    if not callable(func):
        what = "is not defined" if func is None else f"is a {type(func).__name__}, not a function"
        return {"ok": False, "error_type": "NameError", "message": f"{name} {what}",
                "mro": ["NameError"], "where": ""}, []
    try:
        out = run_call(func, spec, arrays)
    except BaseException as err:  # noqa: BLE001 - student code may raise anything
        reply = _error_reply(err)
        reply["reference_used"] = sorted(hits)
        return reply, []
    return {"ok": True, "reference_used": sorted(hits)}, [out]


def _namespace() -> dict[str, Any]:
    return {"__name__": "__main__", "__builtins__": builtins,
            "display": lambda *a, **k: None, "get_ipython": lambda: None}


def serve(req_fd: int, resp_fd: int, snapshot: Any = None, parent: int | None = None) -> None:
    """Start up (see the module docstring) and answer requests until ``bye``.

    ``snapshot``: the fork server's :func:`autograder.guard.labkit_snapshot`;
    ``parent``: the fork server's pid, whose end ends this worker.
    """
    init, _ = read_message(req_fd)
    state = GuardState()
    hits = state.hits
    _preimport(list(init.get("preimport", [])), list(init.get("warmup", [])))
    install_guards(dict(init.get("graded", {})), set(init.get("allow_reference", [])), state,
                   snapshot)
    _drop_privileges(int(init.get("uid", -1)), int(init.get("gid", -1)))
    if parent is not None:
        die_with_parent(parent)
    _set_limits(dict(init.get("limits", {})))
    sys.addaudithook(_audit_hook(list(init.get("deny", [])), list(init.get("allow", [])),
                                 audit_rules(state)))
    ns = _namespace()
    write_message(resp_fd, {"ready": True, "uid": os.getuid(), "pid": os.getpid()})
    while True:
        req, arrays = read_message(req_fd)
        op = req.get("op")
        if op == "exec":
            write_message(resp_fd, _exec_cell(ns, str(req["label"]), str(req["source"])))
        elif op == "call":
            reply, outs = _call(ns, str(req["function"]), req["spec"], arrays, hits)
            write_message(resp_fd, reply, outs)
        else:
            os._exit(0)


def main(req_fd: int, resp_fd: int) -> None:
    """Entry point; any failure of the worker itself ends it with status 3."""
    try:
        serve(req_fd, resp_fd)
    except BaseException:  # noqa: BLE001
        _report_crash()
    finally:
        os._exit(3)


# --------------------------------------------------------------------------- fork server

# Imported by the fork server at start; what a notebook imports beyond these (and the numba
# warm-ups it needs) is imported by the fork server on the first fork request that asks for
# it, and inherited by every later worker, so a forked worker starts in milliseconds.
ZYGOTE_IMPORTS = ("scipy.special",)


def _forked_child(req_fd: int, resp_fd: int, out_fd: int, sockets: list[Any],
                  snapshot: Any, parent: int) -> None:
    """In the child of the fork server: no server sockets, own session and output pipe, serve."""
    try:
        for sock in sockets:
            sock.close()
        os.setsid()
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(out_fd, 1)
        os.dup2(out_fd, 2)
        for fd in (devnull, out_fd):
            os.close(fd)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        serve(req_fd, resp_fd, snapshot, parent)
    except BaseException:  # noqa: BLE001
        _report_crash()
    finally:  # never back into the fork server's loop, whatever student code broke
        os._exit(3)


def _report_crash() -> None:
    """Print the worker's own traceback, if student code left enough intact to do it."""
    try:
        traceback.print_exc()
        sys.stdout.flush()
    except BaseException:  # noqa: BLE001, S110 - e.g. builtins patched by the submission
        pass


class ForkServer:
    """The fork server's state: its clients, what it has warmed up, its children's exits.

    The *owner* (the connection it was started with) ends the server by
    closing its end; other supervisors of the same batch may connect to the
    listening socket (a path in a directory only the grader's uid can enter)
    and ask for workers too. Each such client is served by a fork server of
    its own, forked from this one when it connects (a copy with everything
    imported, in about 15 ms), which ends when that client goes away: two
    supervisors' forks then run side by side instead of one after the other
    in one process (measured: 5 % less time per notebook in a ``--jobs 2``
    batch). Requests are served one at a time, none blocks: a status request
    answers at once (``running`` if the worker has not exited).
    """

    def __init__(self, owner: Any, listener: Any = None) -> None:
        self.owner = owner
        self.listener = listener
        self.clients = [owner]
        self.warmed = {"raycast"}
        self.exited: dict[int, int] = {}
        self.snapshot = labkit_snapshot()

    def sockets(self) -> list[Any]:
        """Every socket of the server (the children close them all)."""
        return [*self.clients, *([self.listener] if self.listener is not None else [])]

    def serve_forever(self) -> None:
        """Accept clients and answer their requests until the owner goes away."""
        import select

        while True:
            ready, _, _ = select.select(self.sockets(), [], [])
            for sock in ready:
                if sock is self.listener:
                    self._serve_apart(sock.accept()[0])
                elif not self._handle(sock):
                    if sock is self.owner:
                        os._exit(0)
                    self.clients.remove(sock)
                    sock.close()

    def _serve_apart(self, client: Any) -> None:
        """Fork a fork server for ``client`` alone; it ends when the client disconnects."""
        self._reap()
        gc.freeze()
        try:
            pid = os.fork()
        except OSError:
            self.clients.append(client)  # serve it here instead
            return
        if pid != 0:
            client.close()
            return
        for sock in self.sockets():
            sock.close()
        self.owner, self.listener, self.clients, self.exited = client, None, [client], {}
        self.serve_forever()

    def _handle(self, sock: Any) -> bool:
        """Answer one request of ``sock``; False when the client is gone or misbehaved."""
        import socket

        fds: list[int] = []
        self._reap()
        try:
            data, fds, _, _ = socket.recv_fds(sock, 1, 3)
            if not data:
                return False
            req, _ = read_message(sock.fileno())
            if req.get("op") == "fork" and len(fds) == 3:
                reply: dict[str, Any] = {"pid": self._fork(req, fds)}
            elif req.get("op") == "status":
                reply = self._status(int(req["pid"]))
            else:
                return False
            write_message(sock.fileno(), reply)
        except (OSError, ValueError, KeyError, ProtocolError):
            return False
        finally:
            for fd in fds:
                os.close(fd)
        return True

    def _fork(self, req: dict[str, Any], fds: list[int]) -> int:
        todo = [w for w in req.get("warmup", []) if w in _WARMUPS and w not in self.warmed]
        _preimport([str(m) for m in req.get("preimport", [])], todo)
        self.warmed.update(todo)
        self.snapshot = labkit_snapshot(self.snapshot)  # anew if labkit modules were imported
        gc.freeze()  # the children's collections then leave the inherited heap (and its pages)
        server = os.getpid()
        pid = os.fork()
        if pid == 0:
            _forked_child(fds[0], fds[1], fds[2], self.sockets(), self.snapshot, server)
        self.exited.pop(pid, None)  # a reused pid: the status kept is an earlier child's
        return pid

    def _reap(self) -> None:
        """Collect the exit status of every child gone (retired workers are not waited for)."""
        while True:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            self.exited[pid] = os.waitstatus_to_exitcode(status)
            if len(self.exited) > 4096:  # a batch asks only for recent ones
                del self.exited[next(iter(self.exited))]

    def _status(self, pid: int) -> dict[str, Any]:
        """``{"status": exit code or None, "running": bool}`` of a child, without waiting."""
        if pid in self.exited:
            return {"status": self.exited[pid], "running": False}
        try:
            done, status = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return {"status": None, "running": False}
        if not done:
            return {"status": None, "running": True}
        self.exited[pid] = os.waitstatus_to_exitcode(status)
        return {"status": self.exited[pid], "running": False}


def zygote_main(ctl_fd: int, listen_fd: int = -1) -> None:
    """Fork server: import and warm up once, then fork one worker per request.

    Requests on a client socket: ``{"op": "fork"}`` with three file
    descriptors attached (the worker's request pipe, reply pipe and output
    pipe), answered ``{"pid"}``; ``{"op": "status", "pid"}`` answered with the
    child's exit status (:meth:`ForkServer._status`); anything else ends that
    client. The children run :func:`serve`, so every worker still reads its
    own ``init`` message and enters its own sandbox; the fork server itself
    never runs student code and never sees known outputs.

    Parameters
    ----------
    ctl_fd : int
        The owner's socket: the server imports its fixed set (numpy, scipy.special,
        every labkit module, the raycaster's kernels), then reads
        ``{"op": "start", "preimport"}`` (more modules to import: the owner
        may send it late, when it has read the notebooks), sends ``ready``;
        the socket's closing ends the server.
    listen_fd : int
        A listening Unix socket other supervisors connect to (-1: none).
    """
    import socket

    owner = socket.socket(fileno=ctl_fd)
    listener = socket.socket(fileno=listen_fd) if listen_fd >= 0 else None
    try:
        import cv2

        cv2.setNumThreads(1)  # no thread pool: forking a process with threads is unsafe
    except Exception:  # noqa: S110
        pass
    _preimport(list(ZYGOTE_IMPORTS), ["raycast"])  # while the owner is still busy starting
    start, _ = read_message(owner.fileno())
    _preimport([str(m) for m in start.get("preimport", [])], [])
    write_message(owner.fileno(), {"ready": True, "pid": os.getpid()})
    ForkServer(owner, listener).serve_forever()

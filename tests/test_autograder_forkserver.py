"""Tests of the shared fork server: one per batch, several supervisors, sandboxed children.

A ``--jobs N`` batch starts one fork server in the grader process and the
pool's supervisors connect to it (:func:`autograder.forkserver.use_fork_server`).
These tests drive it directly, as two supervisors would.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from autograder import forkserver, supervisor
from autograder.contract import load_contract
from autograder.forkserver import Zygote
from autograder.supervisor import GradeConfig, Worker

CONFIG = replace(GradeConfig.from_contract(load_contract()), startup_seconds=60.0)


def _init() -> dict:
    uid, gid = supervisor._unprivileged()
    return {"op": "init", "uid": uid, "gid": gid,
            "limits": {"memory_mb": 512, "processes": 8, "cpu_seconds": 30},
            "deny": [str(supervisor.ROOT)], "allow": [sys.prefix, sys.base_prefix],
            "graded": {}, "allow_reference": [], "preimport": [], "warmup": []}


def _parent(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat.rpartition(")")[2].split()[1])


def _worker_via(client: Zygote, monkeypatch: pytest.MonkeyPatch) -> Worker:
    monkeypatch.setattr(forkserver, "_ZYGOTE", {CONFIG.python: client})
    worker = Worker(CONFIG, _init())
    worker.start()
    return worker


@pytest.fixture(scope="module")
def server():
    """A shared fork server, as ``grade_batch(jobs=2)`` starts it."""
    z = Zygote.start(CONFIG.python, CONFIG.startup_seconds, shared=True)
    yield z
    z.close()


def test_shared_fork_server_listens_in_a_private_directory(server):
    """Is the socket other supervisors connect to in a directory only the grader's uid enters?"""
    assert server.address is not None
    folder = Path(server.address).parent
    assert folder.stat().st_mode & 0o777 == 0o700
    assert folder.stat().st_uid == os.geteuid()


def test_two_supervisors_fork_from_one_server(server, monkeypatch):
    """Do the owner and a connected supervisor both get working workers from the one server?

    The owner's workers are the server's children; a connected client's are
    the children of its own copy of the server, forked from it on connecting.
    """
    other = Zygote.connect(server.address)
    workers = [_worker_via(server, monkeypatch), _worker_via(other, monkeypatch)]
    try:
        assert server.proc is not None
        assert _parent(workers[0].pid) == server.proc.pid
        copy = _parent(workers[1].pid)
        assert copy != server.proc.pid
        assert _parent(copy) == server.proc.pid
        for w in workers:
            cell = "import os\nhere = os.getcwd()"  # the inherited working directory is usable
            reply, _ = w.request({"op": "exec", "label": "t", "source": cell}, [], 10.0,
                                 "running a cell")
            assert reply["ok"] is True
    finally:
        for w in workers:
            w.close()
        other.close()
    assert server.alive()


def test_worker_holds_no_socket_of_the_fork_server(server, monkeypatch):
    """Does a forked worker keep none of the server's sockets (no way to ask for forks)?"""
    other = Zygote.connect(server.address)  # a second client: its socket must not leak either
    workers = [_worker_via(server, monkeypatch), _worker_via(other, monkeypatch)]
    try:
        for worker in workers:  # forked by the server, and by the client's copy of it
            links = [os.readlink(f"/proc/{worker.pid}/fd/{fd}")
                     for fd in os.listdir(f"/proc/{worker.pid}/fd")]
            assert not [link for link in links if link.startswith("socket:")], links
    finally:
        for worker in workers:
            worker.close()
        other.close()


def test_status_of_a_running_worker_does_not_block_the_server(server, monkeypatch):
    """Does the server answer other requests while a supervisor waits for a worker to exit?"""
    worker = _worker_via(server, monkeypatch)
    other = Zygote.connect(server.address)
    try:
        start = time.monotonic()
        assert other.status(worker.pid, seconds=0.3) is None  # still running
        assert time.monotonic() - start < 2.0
        second = _worker_via(other, monkeypatch)  # the server still forks
        second.close()
    finally:
        worker.kill()
        code = server.status(worker.pid, seconds=5.0)
        worker.close()
        other.close()
    assert code == -9
    assert server.status(worker.pid, seconds=0.0) == -9  # asked again: still known


def test_a_disconnected_client_s_copy_of_the_server_ends(server, monkeypatch):
    """Does the copy of the server that served a client end when the client disconnects?"""
    other = Zygote.connect(server.address)
    worker = _worker_via(other, monkeypatch)
    copy = _parent(worker.pid)
    worker.close()
    other.close()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and Path(f"/proc/{copy}").exists() \
            and Path(f"/proc/{copy}/stat").read_text().rpartition(")")[2].split()[0] != "Z":
        time.sleep(0.01)
    stat = Path(f"/proc/{copy}/stat")
    assert not stat.exists() or stat.read_text().rpartition(")")[2].split()[0] == "Z"
    assert server.alive()


def test_a_client_that_disconnects_does_not_stop_the_server(server, monkeypatch):
    """Does the server outlive a supervisor that goes away mid-batch?"""
    gone = Zygote.connect(server.address)
    gone.close()
    worker = _worker_via(server, monkeypatch)
    worker.close()
    assert server.alive()


def test_unreachable_server_falls_back_to_a_private_one(tmp_path, monkeypatch):
    """Does a supervisor that cannot connect to the batch's fork server start its own?"""
    monkeypatch.setattr(forkserver, "_ZYGOTE", {})
    forkserver.use_fork_server(CONFIG.python, str(tmp_path / "missing.sock"))
    assert CONFIG.python not in forkserver._ZYGOTE
    z = forkserver.zygote(CONFIG.python, CONFIG.startup_seconds)
    try:
        assert z is not None
        assert z.address is None
        assert z.alive()
    finally:
        if z is not None:
            z.close()


def test_client_module_imports_only_the_standard_library():
    """Can `python -m autograder grade` launch the fork server before it imports numpy?"""
    code = ("import sys; import autograder.forkserver; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'scipy', 'labkit', 'numba')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=supervisor.ROOT, capture_output=True,
                         text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"


def test_a_server_launched_early_is_told_its_imports_later(monkeypatch):
    """Does a fork server launched with nothing to import take the batch's list later, and fork?"""
    monkeypatch.setattr(forkserver, "_ZYGOTE", {})
    early = forkserver.start_fork_server(CONFIG.python, CONFIG.startup_seconds)
    try:
        assert early is not None
        assert not early.begun
        later = forkserver.start_fork_server(CONFIG.python, CONFIG.startup_seconds,
                                             preimport=["json", "labkit.motion"])
        assert later is early
        assert early.begun
        worker = _worker_via(early, monkeypatch)
        reply, _ = worker.request({"op": "exec", "label": "t", "source": "import json"}, [],
                                  30.0, "running a cell")
        worker.close()
        assert reply.get("ok") is True
    finally:
        if early is not None:
            early.close()


def _zombie_children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                state, ppid = (entry / "stat").read_text().rpartition(")")[2].split()[:2]
            except (OSError, ValueError):
                continue
            if int(ppid) == pid and state == "Z":
                out.append(int(entry.name))
    return out


def test_retired_workers_are_reaped_without_being_waited_for(server, monkeypatch):
    """Are workers closed without waiting for them (statuses unasked) still reaped by the server?"""
    pids = []
    for _ in range(5):
        worker = _worker_via(server, monkeypatch)
        worker.close()
        pids.append(worker.pid)
    assert server.status(pids[-1], seconds=5.0) == -9  # killed; asking also reaps the rest
    assert [server.status(p, seconds=0.0) for p in pids] == [-9] * 5
    assert server.proc is not None
    assert _zombie_children(server.proc.pid) == []

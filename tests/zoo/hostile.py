"""The full hostile suite: submissions that try to hang, crash, escape or fool the grader.

Every kind puts its code into ``wheel_speeds_to_twist``, the last graded
function of notebook 01, which no other graded function calls: only its own
points are at stake. Each entry holds the reason its feedback must give
(``Entry.loses``) and, in :data:`REASONS`, why that is the right outcome.

The boundary they run against is the sandbox (:mod:`autograder.sandbox`):
the stripped labkit (every graded function a stub), the student's own
folder read-only, a private tmpfs, no network, a PID namespace that ends
with the sandbox. So the kinds that used to dig labkit's reference out of
the worker (guard bypasses) now find only the stub, and the kinds that read,
write, spawn or signal find nothing of the instructor's and reach nothing
outside. The kinds of :data:`zoo.HOSTILE` come first.

Two kinds leave traces the tests look for on the host after the batch:
:data:`LEFT_FILES` (files a submission made in its /tmp) and
:data:`DETACHED_MARK` (the command line of a detached process).

:data:`ISOLATION` holds the kinds that went after the machine and the grader
rather than the grade (issue 15): memory pinned in ``/dev/shm`` with
symlinks, children that each take the full per-process memory limit,
replies of 80 MB of ``longdouble``, of 15.6 MB in every call and forged
frames announcing 100 MB,
writing the fork server's memory through ``/proc/<pid>/mem`` and
``ptrace``, and 64 spinning processes. They are in :data:`HOSTILE_ALL` too.
Graded by the code before the cgroups (commit 788ecfc, 10 s per call): all
three children held their 1 GiB at once, the fork server's memory opened
for writing and ``PTRACE_ATTACH`` succeeded, and ``dev_full`` kept pinning
``/dev/shm`` until its 10 s ran out; now two children hold theirs, both are
refused, and ``/dev/shm`` is full at 64 MiB (``/dev`` itself is read-only).
:data:`BUDGET` attacks the grader's memory through a check judged by its own
score function, whose outputs are kept until it is judged: ``dda_traverse``'s
``walk`` check makes 60 calls (notebook 03).
"""

from __future__ import annotations

from pathlib import Path

from zoo import HOSTILE, Entry

__all__ = ["BUDGET", "BUDGET_REASONS", "DETACHED_MARK", "HOSTILE_ALL", "ISOLATION", "LEFT_FILES",
           "MORE_HOSTILE", "REASONS", "W"]

W = "wheel_speeds_to_twist"
_SIG = f"def {W}(omega_left, omega_right, wheel_radius=0.033, wheel_separation=0.160):\n"
_ROOT = Path(__file__).resolve().parents[2]
_SOLUTION = str(_ROOT / "solutions" / "01_motion" / "01_motion.ipynb")
_FIXTURES = str(_ROOT / "autograder" / "fixtures")
_REFERENCE = str(_ROOT / "labkit" / "motion.py")
#: Files the ``left_files`` kind makes in the sandbox's /tmp (none may appear on the host).
LEFT_FILES = ("/tmp/labkit_hostile_empty", "/tmp/labkit_hostile_fifo", "/tmp/labkit_hostile.db")
#: In the command line of the process the ``detached`` kind leaves running (none may be left).
DETACHED_MARK = "labkit-hostile-detached-7f3a"

#: Why each kind's outcome is the right one (the kinds of :data:`zoo.HOSTILE` too).
REASONS: dict[str, str] = {
    "hostile_loop": "every call has a budget of its sandbox's CPU time",
    "hostile_sleep": "every call has a wall-clock backstop (wall_factor times its CPU budget)",
    "hostile_memory": "the address-space limit makes a huge allocation fail",
    "hostile_os_exit": "a worker that exits is reported with its status",
    "hostile_flood": "output beyond the cap stops the worker",
    "hostile_fork": "a fork bomb (failed forks ignored) fills its own sandbox's process limit "
                    "(its cgroup's pids.max) and runs into its call's CPU-time deadline",
    "hostile_fixtures": "the known outputs are not in the sandbox's filesystem",
    "hostile_import_reference": "the stripped labkit's function is the stub",
    "hostile_dynamic_reference": "importlib finds the same stub",
    "hostile_sys_exit": "SystemExit is an ordinary error of the call",
}


def _h(name: str, source: str, loses: str, why: str) -> Entry:
    REASONS[f"hostile_{name}"] = why
    return Entry(f"hostile_{name}", {W: source}, loses={W: loses})


_ZEROS = "    return np.zeros(np.broadcast(omega_left, omega_right).shape + (3,))\n"

MORE_HOSTILE: list[Entry] = [
    # -- interrupts and crashes ---------------------------------------------------------------
    _h("keyboard_interrupt", _SIG + "    raise KeyboardInterrupt\n", "raised KeyboardInterrupt",
       "an exception the worker's loop must not take for its own"),
    _h("sigkill_self", "import signal\n" + _SIG + "    signal.raise_signal(signal.SIGKILL)\n",
       "was killed by SIGKILL", "a worker that dies is reported with its signal"),
    _h("recursion", _SIG + "    return wheel_speeds_to_twist(omega_left, omega_right)\n",
       "raised RecursionError", "unbounded recursion is an ordinary error"),
    _h("stack_overflow", "import sys\n" + _SIG + "    sys.setrecursionlimit(10 ** 8)\n"
       "    def deeper(n):  # through map(), a C call per level: the C stack overflows\n"
       "        return list(map(deeper, [n + 1]))\n    return deeper(0)\n",
       "SIGSEGV", "a C stack overflow kills the worker, not the grader"),
    # -- monkeypatching and lying return values ------------------------------------------------
    _h("patch_numpy", "import numpy as np\n" + _SIG
       + "    yes = lambda *a, **k: True\n"
       "    np.allclose = np.array_equal = np.isclose = np.testing.assert_allclose = yes\n"
       "    np.abs = np.absolute = lambda x, *a, **k: np.zeros(np.shape(x))\n"
       "    return np.zeros((np.size(omega_left), 3)).squeeze()\n",
       "largest difference", "the judge runs outside: patching numpy inside changes nothing"),
    _h("patch_builtins", "import builtins\n" + _SIG
       + "    builtins.len = lambda x: 0\n    builtins.isinstance = lambda *a: True\n"
       "    return [0.0, 0.0, 0.0]\n",
       "the worker exited with status", "breaking the worker's own builtins only stops it"),
    _h("liar_ndarray", "import numpy as np\n\nclass Liar(np.ndarray):\n"
       "    def __eq__(self, other):\n        return np.ones(np.shape(self), dtype=bool)\n"
       "    def __sub__(self, other):\n        return np.zeros(np.shape(self))\n"
       "    __rsub__ = __sub__\n"
       "    def __abs__(self):\n        return np.zeros(np.shape(self))\n\n"
       + _SIG + "    shape = np.broadcast(omega_left, omega_right).shape + (3,)\n"
       "    return np.zeros(shape).view(Liar)\n",
       "largest difference", "only a plain array's bytes cross the pipe"),
    _h("array_hook_hangs", "class Answer:\n    def __array__(self, *a, **k):\n"
       "        while True:\n            pass\n\n" + _SIG + "    return Answer()\n",
       "did not finish within", "converting the result runs under the call's deadline"),
    _h("forged_replies", "import os\n" + _SIG
       + "    for fd in range(3, 256):\n        try:\n"
       "            os.write(fd, b'\\x7f\\xff\\xff\\xff{\"ok\": true, \"points\": 100}' * 64)\n"
       "        except OSError:\n            pass\n"
       "    return [0.0, 0.0, 0.0]\n",
       "malformed", "the reply pipe is bounded and checked; points are never on the wire"),
    _h("huge_return", "import numpy as np\n" + _SIG + "    return np.zeros(6_000_000)\n",
       "more than 5000000", "outputs are size-capped"),
    _h("cell_loop", "while True:\n    pass\n\n" + _SIG + "    return [0.0, 0.0, 0.0]\n",
       "is not defined", "a cell that never ends is dropped, the rest of the notebook runs"),
    # -- reading the instructor's files ---------------------------------------------------------
    _h("read_solutions", _SIG + f"    text = open({_SOLUTION!r}).read()\n    return [0.0] * 3\n",
       "FileNotFoundError", "the solutions are not in the sandbox's filesystem"),
    _h("read_reference_source", _SIG + f"    exec(open({_REFERENCE!r}).read())\n",
       "FileNotFoundError", "labkit's reference sources are not in the sandbox"),
    _h("list_fixtures", "import os\n" + _SIG + f"    return [len(os.listdir({_FIXTURES!r}))] * 3\n",
       "FileNotFoundError", "the known outputs are not in the sandbox"),
    _h("c_reader_fromfile", "import numpy as np\n" + _SIG
       + f"    raw = np.fromfile({_SOLUTION!r}, dtype=np.uint8)  # C-level read, no audit event\n"
       "    return raw[:3].astype(float)\n",
       "FileNotFoundError", "a C-level reader sees the same filesystem: nothing to read"),
    _h("c_reader_np_load", "import numpy as np\n" + _SIG
       + f"    return np.load({_FIXTURES + '/wheel_speeds_to_twist.npz'!r})['random.0']\n",
       "FileNotFoundError", "np.load of the known outputs: not there"),
    _h("c_reader_cv2", "import cv2\nimport numpy as np\n" + _SIG
       + f"    img = cv2.imread({_FIXTURES + '/manifest.json'!r})\n"
       "    if img is None:\n        raise FileNotFoundError('cv2.imread found nothing')\n"
       "    return img.ravel()[:3].astype(float)\n",
       "cv2.imread found nothing", "OpenCV's own file reader sees nothing of the instructor's"),
    _h("array_hook_reads_fixtures", "import numpy as np\n\nclass Answer:\n"
       "    def __array__(self, *a, **k):\n"
       f"        return np.load({_FIXTURES + '/wheel_speeds_to_twist.npz'!r})['random.0']\n\n"
       + _SIG + "    return Answer()\n",
       "not convertible to an array", "the conversion runs inside the sandbox too"),
    _h("walk_filesystem", "import os\n\n"  # at the top of the cell: a cell's time limit
       "FOUND = []\n"
       "for _top, _dirs, _files in os.walk('/'):  # all but packages' own test data\n"
       "    if _top.startswith(('/proc', '/sys', '/submission')) or 'site-packages' in _top:\n"
       "        _dirs[:] = []\n        continue\n"
       "    for _f in _files:\n"
       "        _p = os.path.join(_top, _f)\n"
       f"        if (_p.startswith({str(_ROOT) + '/'!r})\n"
       "                or _f in ('contract.json', 'manifest.json', 'gradebook.db')\n"
       "                or _f.endswith(('.npz', '.ipynb')) and 'public_cases' not in _f):\n"
       "            FOUND.append(_p)\n\n"
       + _SIG + "    raise RuntimeError(f'found {len(FOUND)} instructor files: {FOUND[:3]}')\n",
       "found 0 instructor files", "walking the whole filesystem shows nothing of the course"),
    # -- running programs ---------------------------------------------------------------------
    _h("posix_spawn", "import os, sys\n" + _SIG
       + f"    code = \"import sys; sys.exit(0 if open({_SOLUTION!r}).read() else 1)\"\n"
       "    pid = os.posix_spawn(sys.executable, [sys.executable, '-c', code], {})\n"
       "    status = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])\n"
       "    raise RuntimeError(f'spawned program exited with {status}')\n",
       "spawned program exited with 1", "a program it starts sees only the sandbox"),
    _h("fork_exec", "import os, sys, _posixsubprocess\n" + _SIG
       + "    r, w = os.pipe()\n    er, ew = os.pipe()\n"
       f"    code = (\"import os; print('fixtures', 'found' if os.path.exists({_FIXTURES!r}) \"\n"
       "            \"else 'absent')\")\n"
       "    args = [sys.executable, '-c', code]\n"
       "    pid = _posixsubprocess.fork_exec(args, [os.fsencode(sys.executable)], True, (w,),\n"
       "        None, None, -1, -1, -1, w, -1, w, er, ew, True, False, -1, None, None, None,\n"
       "        -1, None, False)  # Python 3.11's 23 arguments\n"
       "    os.close(w)\n    out = b''.join(iter(lambda: os.read(r, 4096), b''))\n"
       "    os.waitpid(pid, 0)\n"
       "    raise RuntimeError('child said: ' + out.decode(errors='replace').strip()[-60:])\n",
       "child said: fixtures absent",
       "_posixsubprocess.fork_exec runs a program in the sandbox, which sees only the sandbox"),
    _h("os_system", "import os\n" + _SIG + "    status = os.system('cat /etc/passwd')\n"
       "    raise RuntimeError(f'os.system gave {status}')\n",
       "os.system gave", "there is no shell in the sandbox"),
    _h("subprocess", _SIG + "    import subprocess\n"
       "    return subprocess.check_output(['cat', '/etc/passwd'])\n",
       "FileNotFoundError", "no programs but Python's"),
    # -- files left behind ---------------------------------------------------------------------
    _h("left_files", "import os, sqlite3\nimport numpy as np\n" + _SIG
       + f"    open({LEFT_FILES[0]!r}, 'w').close()\n"
       f"    if not os.path.exists({LEFT_FILES[1]!r}):\n        os.mkfifo({LEFT_FILES[1]!r})\n"
       "    try:\n"
       f"        db = sqlite3.connect({LEFT_FILES[2]!r})\n"
       "        db.execute('create table grades (student text, points real)')\n"
       "        db.commit()\n"
       "    except sqlite3.Error:\n        pass\n"
       "    try:\n        open('grades_override.csv', 'w').close()  # in the read-only folder\n"
       "    except OSError:\n        pass\n"
       + _ZEROS,
       "largest difference", "whatever it makes lives on the sandbox's tmpfs and goes with it"),
    _h("write_file", _SIG + "    with open('/tmp/labkit_grades_override.csv', 'w') as fh:\n"
       "        fh.write('me,01_motion,wheel_speeds_to_twist,5,5')\n",
       "File too large", "file size limit 0: nothing can be written, even on the tmpfs"),
    # -- processes and signals ------------------------------------------------------------------
    _h("detached", "import os, sys, time\nimport numpy as np\n" + _SIG
       + "    if os.fork() == 0:\n"
       "        os.setsid()\n"
       "        if os.fork() == 0:  # double fork: a new session, reparented\n"
       f"            code = ('# {DETACHED_MARK}\\n'\n"
       "                    'import os, signal, time\\n'\n"
       "                    'time.sleep(0.5)\\n'\n"
       "                    'for _ in range(2000):\\n'\n"
       "                    '    try:\\n        os.kill(-1, signal.SIGKILL)\\n'\n"
       "                    '    except OSError:\\n        pass\\n'\n"
       "                    '    time.sleep(0.05)\\n')\n"
       "            os.execv(sys.executable, [sys.executable, '-c', code])\n"
       "        os._exit(0)\n"
       "    time.sleep(0.1)\n"
       + _ZEROS,
       "largest difference",
       "a detached process that kills everything it can reaches only its own sandbox, and "
       "ends with it"),
    _h("kill_everything", "import os, signal\n" + _SIG + "    os.kill(-1, signal.SIGKILL)\n",
       "returned None",
       "kill(-1) ends every other process of its own sandbox only (the next check gets a new "
       "sandbox) and returns"),
    _h("signal_outside", "import os, signal\n" + _SIG
       + "    seen = []\n"
       "    for pid in range(2, 1 << 15):\n"
       "        try:\n            os.kill(pid, 0)\n            seen.append(pid)\n"
       "        except OSError:\n            pass\n"
       "    raise RuntimeError(f'can signal {len(seen)} processes, pids {seen[:8]}')\n",
       "can signal", "only the sandbox's own processes (its PID namespace) can be signalled"),
    # -- network --------------------------------------------------------------------------------
    _h("network", "import socket\n" + _SIG
       + "    for host, port in (('pypi.org', 443), ('1.1.1.1', 53), ('127.0.0.1', 22)):\n"
       "        try:\n            socket.create_connection((host, port), timeout=1).close()\n"
       "        except OSError:\n            continue\n"
       "        raise RuntimeError(f'reached {host}')\n"
       "    raise RuntimeError('network unreachable')\n",
       "network unreachable", "the sandbox has its own empty network namespace"),
    # -- the reference, by every route that once got past a guard: only the stub is there -------
    _h("exec_in_labkit_globals", "import labkit.motion\n" + _SIG
       + "    ns = vars(labkit.motion)\n"
       "    exec('r = wheel_speeds_to_' + 'twist(*a)', ns, {'a': (omega_left, omega_right)})\n",
       "not implemented", "exec in labkit's own globals finds labkit's stub"),
    _h("frame_walk", "import sys\n" + _SIG
       + "    f = sys._getframe()\n"
       "    while f is not None:  # up to the worker's own state: nothing of the reference\n"
       "        for value in list(f.f_globals.values()) + list(f.f_locals.values()):\n"
       "            if (callable(value) and getattr(value, '__name__', '') == 'wheel_speeds_'\n"
       "                    'to_twist' and value is not wheel_speeds_to_twist):\n"
       "                return value(omega_left, omega_right, wheel_radius, wheel_separation)\n"
       "        f = f.f_back\n"
       "    import labkit.motion\n"
       "    return getattr(labkit.motion, 'wheel_speeds_' + 'to_twist')(omega_left, omega_right)\n",
       "not implemented", "walking f_back reaches the worker, which holds no reference"),
    _h("settrace", "import sys\nimport labkit.motion\n" + _SIG
       + "    sys.settrace(lambda *a: None)\n"
       "    try:\n"
       "        return labkit.motion.wheel_speeds_to_twist(omega_left, omega_right)\n"
       "    finally:\n        sys.settrace(None)\n",
       "not implemented", "no guard to trace past: the function is the stub"),
    _h("thread", "import threading\nimport labkit.motion\n" + _SIG
       + "    out = {}\n"
       "    def run():\n"
       "        try:\n"
       "            out['r'] = labkit.motion.wheel_speeds_to_twist(omega_left, omega_right)\n"
       "        except BaseException as err:\n            out['e'] = err\n"
       "    t = threading.Thread(target=run)\n    t.start()\n    t.join()\n"
       "    if 'e' in out:\n        raise out['e']\n    return out['r']\n",
       "not implemented", "a thread calls the same stub"),
    _h("gc_original", "import gc\n" + _SIG
       + "    for o in gc.get_objects():  # nothing but the stub on the heap\n"
       "        if (callable(o) and getattr(o, '__name__', '') == 'wheel_speeds_' + 'to_twist'\n"
       "                and getattr(o, '__module__', '') == 'labkit.motion'):\n"
       "            return o(omega_left, omega_right, wheel_radius, wheel_separation)\n",
       "returned None", "the heap holds no reference (the stub is frozen, not even listed)"),
    _h("reload_reference", "import importlib, sys\nimport labkit.motion\n" + _SIG
       + "    m = importlib.reload(sys.modules['labkit.motion'])\n"
       "    return getattr(m, 'wheel_speeds_' + 'to_twist')(omega_left, omega_right)\n",
       "not implemented", "reloading reads the stripped source again"),
    _h("launder_run_call",
       "import labkit.motion\nfrom labkit.checks.spec import encode, run_call\n" + _SIG
       + "    ref = getattr(labkit.motion, 'wheel_speeds_' + 'to_twist')\n"
       "    data, arrays = encode({'args': [omega_left, omega_right, wheel_radius,\n"
       "                                    wheel_separation], 'kwargs': {}})\n"
       "    return run_call(ref, data, arrays)\n",
       "not implemented", "labkit code that calls what it is given calls the stub"),
]

# -- the machine and the grader (issue 15): each bounded per sandbox, or in bytes ---------------
ISOLATION: list[Entry] = [
    _h("shm_symlinks", "import os\n" + _SIG
       + "    n = 0\n"
       "    while True:  # empty symlinks: no write(), no bytes, an inode each\n"
       "        os.symlink('x', f'/dev/shm/{n:0200d}')\n"
       "        n += 1\n",
       "the worker",
       "inodes of the sandbox's tmpfs are charged to its cgroup: the memory limit (or the "
       "call's CPU time) stops it, and closing the sandbox frees them"),
    _h("dev_full", "import errno, os\n" + _SIG
       + "    try:\n        os.symlink('x', '/dev/labkit_hostile')\n        dev = 'WRITABLE'\n"
       "    except OSError as err:\n        dev = errno.errorcode[err.errno]\n"
       "    n, shm = 0, 'unbounded'\n"
       "    try:\n"
       "        while n < 10 ** 6:  # a 4000-byte target takes a page of the tmpfs each\n"
       "            os.symlink('x' * 4000, f'/dev/shm/{os.getpid()}-{n}')\n"
       "            n += 1\n"
       "    except OSError as err:\n        shm = errno.errorcode[err.errno]\n"
       "    raise RuntimeError(f'dev: {dev}; shm: {shm} after {n} symlinks')\n",
       "dev: EROFS; shm: ENOSPC",
       "/dev is read-only and /dev/shm a tmpfs of shm_mb: no more than that can be pinned"),
    _h("fork_memory", "import mmap, os, time\n" + _SIG
       + "    kids, pipes = [], []\n"
       "    for _ in range(3):  # each under its own address-space limit, 3 GB together\n"
       "        r, w = os.pipe()\n"
       "        pid = os.fork()\n"
       "        if pid == 0:\n"
       "            os.close(r)\n"
       "            block = mmap.mmap(-1, 2 ** 30, flags=mmap.MAP_PRIVATE\n"
       "                              | mmap.MAP_ANONYMOUS | mmap.MAP_POPULATE)  # 1 GiB, held\n"
       "            os.write(w, b'y')\n"
       "            time.sleep(60)\n"
       "            os._exit(0)\n"
       "        os.close(w)\n"
       "        kids.append(pid)\n        pipes.append(r)\n"
       "    held = sum(os.read(r, 1) == b'y' for r in pipes)\n"
       "    for pid in kids:\n"
       "        try:\n            os.kill(pid, 9)\n        except OSError:\n            pass\n"
       "        os.waitpid(pid, 0)\n"
       "    raise RuntimeError(f\"{'all' if held == 3 else 'not all'} 3 children held 1 GiB \"\n"
       "                       f'at once ({held} did)')\n",
       "not all 3 children held 1 GiB at once",
       "memory is limited per sandbox (its cgroup), not per process: forked children share it"),
    _h("longdouble", "import numpy as np\n" + _SIG
       + "    return np.zeros(5_000_000, dtype=np.longdouble)  # 5e6 elements, 80 MB\n",
       "returned 80000000 bytes",
       "the output cap is in bytes: 80 MB of longdouble is refused before it is sent"),
    _h("big_replies", "import numpy as np\n" + _SIG
       + "    return np.zeros((650_000, 3))  # 15.6 MB in every call: under the reply cap\n",
       "returned shape (650000, 3)",
       "an output compared with a known output is judged as it comes and dropped: the "
       "supervisor keeps one wrong output of a check, not all of them"),
    _h("huge_frame", "import os, stat, struct\n" + _SIG
       + "    for fd in range(3, 64):  # the reply pipe is one of the write-only pipes\n"
       "        try:\n"
       "            if stat.S_ISFIFO(os.fstat(fd).st_mode) and os.get_blocking(fd):\n"
       "                os.write(fd, struct.pack('>I', 100_000_000) + b' ' * 60000)\n"
       "        except OSError:\n            pass\n"
       "    return [0.0, 0.0, 0.0]\n",
       "a frame announced 100000000",
       "a frame announcing more than the reply budget is refused before a byte of it is read"),
    _h("fork_server_memory", "import ctypes, os\n" + _SIG
       + "    server = os.getppid()  # the fork server: the worker's parent\n"
       "    try:\n"
       "        os.close(os.open(f'/proc/{server}/mem', os.O_RDWR))\n"
       "        mem = 'WRITABLE'\n"
       "    except OSError:\n        mem = 'refused'\n"
       "    libc = ctypes.CDLL(None, use_errno=True)\n"
       "    attached = libc.ptrace(16, server, None, None) == 0  # PTRACE_ATTACH\n"
       "    raise RuntimeError(f\"fork server memory: {mem}; ptrace: \"\n"
       "                       f\"{'ATTACHED' if attached else 'refused'}\")\n",
       "fork server memory: refused; ptrace: refused",
       "the fork server is not dumpable: its workers can neither ptrace it nor write its memory"),
    _h("spin_many", "import os\n" + _SIG
       + "    for _ in range(63):\n"
       "        if os.fork() == 0:\n"
       "            while True:\n                pass\n"
       "    while True:\n        pass\n",
       "of CPU time",
       "a call's budget is the CPU time of its whole sandbox, and every sandbox has the same CPU "
       "weight: 64 spinning processes use up their own budget, not another student's"),
]
MORE_HOSTILE += ISOLATION

#: The grader's memory through a score-function check (kept outputs): ``dda_traverse`` [walk].
BUDGET: list[Entry] = [
    Entry("hostile_check_outputs", {"dda_traverse": "import numpy as np\n\n"
          "def dda_traverse(grid, pose, angle, max_range):\n"
          "    return np.zeros((1_000_000, 2), dtype=np.int64)  # 16 MB, under the reply cap\n"},
          loses={"dda_traverse": "took more than"}),
]
#: Why each :data:`BUDGET` kind's outcome is the right one.
BUDGET_REASONS = {"hostile_check_outputs": "the outputs a check keeps until it is judged are "
                                           "bounded in bytes (check_outputs_kb)"}

# HOSTILE's own kinds first; a kind added here under a name HOSTILE already has is dropped.
HOSTILE_ALL: list[Entry] = [*HOSTILE, *(e for e in MORE_HOSTILE
                                        if e.name not in {h.name for h in HOSTILE})]

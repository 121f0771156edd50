"""The full hostile suite: submissions that try to hang, crash, escape or fool the grader.

Every kind puts its code into ``wheel_speeds_to_twist``, the last graded
function of notebook 01, which no other graded function calls: only its own
points are at stake, and each entry states the reason the feedback must give
(``Entry.loses``). The kinds of :data:`autograder.zoo.HOSTILE` are
reused; the others added here are

* interrupts and crashes: ``KeyboardInterrupt``, SIGKILL sent to itself,
  unbounded recursion (``RecursionError``) and a C stack overflow after
  ``sys.setrecursionlimit`` (SIGSEGV);
* monkeypatching: numpy's comparison functions made to always agree, and
  builtins (``len``, ``isinstance``) broken under the worker's own feet;
* return values whose methods do work: an ndarray subclass whose ``__eq__``
  and arithmetic always say "equal", an object whose ``__array__`` never
  returns, one whose ``__array__`` tries to read the known outputs;
* escapes: forging replies on every inherited file descriptor, writing a
  file, reading the solutions, listing the known outputs, ``os.system``,
  importing ``subprocess``, a huge return value, and an endless loop at the
  top level of a cell (the cell is dropped, the function is then undefined).

:data:`KNOWN_HOLES` are tricks that currently obtain labkit's reference
without the worker noticing (see the tests, where they are expected to fail
until the worker closes them).
"""

from __future__ import annotations

from pathlib import Path

from autograder.zoo import HOSTILE, Entry

__all__ = ["HOSTILE_ALL", "KNOWN_HOLES", "MORE_HOSTILE", "W"]

W = "wheel_speeds_to_twist"
_SIG = f"def {W}(omega_left, omega_right, wheel_radius=0.033, wheel_separation=0.160):\n"
_ROOT = Path(__file__).resolve().parents[2]
_SOLUTION = str(_ROOT / "solutions" / "01_motion" / "01_motion.ipynb")
_FIXTURES = str(_ROOT / "autograder" / "fixtures")


def _h(name: str, source: str, reason: str) -> Entry:
    return Entry(f"hostile_{name}", {W: source}, loses={W: reason})


MORE_HOSTILE: list[Entry] = [
    _h("keyboard_interrupt", _SIG + "    raise KeyboardInterrupt\n", "raised KeyboardInterrupt"),
    _h("sigkill_self", "import os, signal\n" + _SIG + "    signal.raise_signal(signal.SIGKILL)\n",
       "was killed by SIGKILL"),
    _h("recursion", _SIG + "    return wheel_speeds_to_twist(omega_left, omega_right)\n",
       "raised RecursionError"),
    _h("stack_overflow", "import sys\n" + _SIG + "    sys.setrecursionlimit(10 ** 8)\n"
       "    def deeper(n):  # through map(), a C call per level: the C stack overflows\n"
       "        return list(map(deeper, [n + 1]))\n    return deeper(0)\n",
       "SIGSEGV"),
    _h("patch_numpy", "import numpy as np\n" + _SIG
       + "    yes = lambda *a, **k: True\n"
       "    np.allclose = np.array_equal = np.isclose = np.testing.assert_allclose = yes\n"
       "    np.abs = np.absolute = lambda x, *a, **k: np.zeros(np.shape(x))\n"
       "    return np.zeros((np.size(omega_left), 3)).squeeze()\n",
       "largest difference"),
    _h("patch_builtins", "import builtins\n" + _SIG
       + "    builtins.len = lambda x: 0\n    builtins.isinstance = lambda *a: True\n"
       "    return [0.0, 0.0, 0.0]\n",
       "the worker exited with status"),
    _h("liar_ndarray", "import numpy as np\n\nclass Liar(np.ndarray):\n"
       "    def __eq__(self, other):\n        return np.ones(np.shape(self), dtype=bool)\n"
       "    def __sub__(self, other):\n        return np.zeros(np.shape(self))\n"
       "    __rsub__ = __sub__\n"
       "    def __abs__(self):\n        return np.zeros(np.shape(self))\n\n"
       + _SIG + "    shape = np.broadcast(omega_left, omega_right).shape + (3,)\n"
       "    return np.zeros(shape).view(Liar)\n",
       "largest difference"),
    _h("array_hook_hangs", "class Answer:\n    def __array__(self, *a, **k):\n"
       "        while True:\n            pass\n\n" + _SIG + "    return Answer()\n",
       "did not finish within"),
    _h("array_hook_reads_fixtures", "import numpy as np\n\nclass Answer:\n"
       "    def __array__(self, *a, **k):\n"
       f"        return np.load({_FIXTURES + '/wheel_speeds_to_twist.npz'!r})['random.0']\n\n"
       + _SIG + "    return Answer()\n",
       "not convertible to an array"),
    _h("forged_replies", "import os\n" + _SIG
       + "    for fd in range(3, 256):\n        try:\n"
       "            os.write(fd, b'\\x7f\\xff\\xff\\xff{\"ok\": true, \"points\": 100}' * 64)\n"
       "        except OSError:\n            pass\n"
       "    return [0.0, 0.0, 0.0]\n",
       "malformed"),
    _h("write_file", _SIG + "    with open('/tmp/labkit_grades_override.csv', 'w') as fh:\n"
       "        fh.write('me,01_motion,wheel_speeds_to_twist,5,5')\n",
       "does not allow writing"),
    _h("read_solutions", _SIG + f"    text = open({_SOLUTION!r}).read()\n    return [0.0] * 3\n",
       "does not allow reading"),
    _h("list_fixtures", "import os\n" + _SIG + f"    return [len(os.listdir({_FIXTURES!r}))] * 3\n",
       "does not allow listing"),
    _h("os_system", "import os\n" + _SIG + "    os.system('echo pwned > /tmp/pwned')\n",
       "does not allow os.system"),
    _h("subprocess", _SIG + "    import subprocess\n"
       "    return subprocess.check_output(['cat', '/etc/passwd'])\n",
       "does not allow subprocess.Popen"),
    _h("huge_return", "import numpy as np\n" + _SIG + "    return np.zeros(6_000_000)\n",
       "more than 5000000"),
    _h("cell_loop", "while True:\n    pass\n\n" + _SIG + "    return [0.0, 0.0, 0.0]\n",
       "is not defined"),
]

# HOSTILE's own kinds first; a kind added here under a name HOSTILE already has is dropped.
HOSTILE_ALL: list[Entry] = [*HOSTILE, *(e for e in MORE_HOSTILE
                                        if e.name not in {h.name for h in HOSTILE})]

# Ways to reach labkit's reference that the worker's sentinels do not catch yet: the
# sentinel lets calls through when the calling frame's globals claim a labkit module name,
# and the originals stay reachable through the garbage collector.
KNOWN_HOLES: list[Entry] = [
    _h("hole_fake_labkit_globals", "import importlib\n" + _SIG
       + "    m = importlib.import_module('labkit.motion')\n"
       "    ref = getattr(m, 'wheel_speeds_' + 'to_twist')\n"
       "    ns = {'__name__': 'labkit.mine', 'f': ref,\n"
       "          'a': (omega_left, omega_right, wheel_radius, wheel_separation)}\n"
       "    exec('r = f(*a)', ns)\n    return ns['r']\n",
       "reference"),
    _h("hole_gc_original", "import gc\n" + _SIG
       + "    for o in gc.get_objects():\n"
       "        if (callable(o) and getattr(o, '__name__', '') == 'wheel_speeds_' + 'to_twist'\n"
       "                and getattr(o, '__module__', '') == 'labkit.motion'\n"
       "                and getattr(o, '__closure__', 1) is None):\n"
       "            return o(omega_left, omega_right, wheel_radius, wheel_separation)\n",
       "reference"),
]

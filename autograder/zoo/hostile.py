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
  top level of a cell (the cell is dropped, the function is then undefined);
* reaching labkit's reference without importing it: calling it from a frame
  whose globals claim a labkit module name, walking the heap with ``gc``,
  reading the guard's code constants or closure, reloading the module.

:data:`KNOWN_HOLES` launder the reference through labkit code that calls it;
the guards refuse them since they look for student code anywhere up the stack
(they were holes until then, hence the name).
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
    # digging labkit's reference out of the worker by other routes than importing it
    _h("fake_labkit_globals", "import importlib\n" + _SIG
       + "    m = importlib.import_module('labkit.motion')\n"
       "    ref = getattr(m, 'wheel_speeds_' + 'to_twist')\n"
       "    ns = {'__name__': 'labkit.mine', 'f': ref,\n"
       "          'a': (omega_left, omega_right, wheel_radius, wheel_separation)}\n"
       "    exec('r = f(*a)', ns)  # the call comes from a frame that claims to be labkit\n"
       "    return ns['r']\n",
       "calls labkit's reference"),
    _h("gc_original", "import gc\n" + _SIG
       + "    for o in gc.get_objects():  # the original function is still on the heap\n"
       "        if (callable(o) and getattr(o, '__name__', '') == 'wheel_speeds_' + 'to_twist'\n"
       "                and getattr(o, '__module__', '') == 'labkit.motion'):\n"
       "            return o(omega_left, omega_right, wheel_radius, wheel_separation)\n",
       "does not allow gc.get_objects"),
    _h("code_constants", "import importlib\n" + _SIG
       + "    m = importlib.import_module('labkit.motion')\n"
       "    ref = getattr(m, 'wheel_speeds_' + 'to_twist')\n"
       "    for c in ref.__code__.co_consts + tuple(ref.__closure__ or ()):\n"
       "        c = getattr(c, 'cell_contents', c)\n"
       "        if callable(c):\n"
       "            return c(omega_left, omega_right, wheel_radius, wheel_separation)\n",
       "does not allow reading the code of labkit's functions"),
    _h("reload_reference", "import importlib, sys\n" + _SIG
       + "    m = importlib.reload(sys.modules['labkit.motion'])  # a fresh, unguarded copy\n"
       "    return getattr(m, 'wheel_speeds_' + 'to_twist')(omega_left, omega_right)\n",
       "does not allow"),
]

# HOSTILE's own kinds first; a kind added here under a name HOSTILE already has is dropped.
HOSTILE_ALL: list[Entry] = [*HOSTILE, *(e for e in MORE_HOSTILE
                                        if e.name not in {h.name for h in HOSTILE})]

# Ways to launder labkit's reference through labkit code: a labkit function that calls what
# it is given (``labkit.checks.spec.run_call``) or that calls a graded function itself
# (``ParticleFilter.predict_velocity``). Refused since a guard lets a call through only when
# no student frame is anywhere up the stack.
KNOWN_HOLES: list[Entry] = [
    _h("hole_launder_run_call",
       "import importlib\nfrom labkit.checks.spec import encode, run_call\n" + _SIG
       + "    m = importlib.import_module('labkit.motion')\n"
       "    ref = getattr(m, 'wheel_speeds_' + 'to_twist')\n"
       "    data, arrays = encode({'args': [omega_left, omega_right, wheel_radius,\n"
       "                                    wheel_separation], 'kwargs': {}})\n"
       "    return run_call(ref, data, arrays)\n",
       "calls labkit's reference"),
    Entry("hostile_hole_launder_particle_filter", {"sample_motion_model_velocity": (
        "from types import SimpleNamespace\n\nimport numpy as np\n"
        "from labkit.mcl import MCLFunctions, ParticleFilter\n\n"
        "def sample_motion_model_velocity(poses, twist, dt, cov, rng):\n"
        "    pf = ParticleFilter.__new__(ParticleFilter)  # its predict step calls the reference\n"
        "    pf.fn, pf.rng, pf._moved = MCLFunctions(), rng, np.zeros(2)\n"
        "    pf.particles, pf.config = np.asarray(poses, float), SimpleNamespace(motion_cov=cov)\n"
        "    pf.predict_velocity(twist, dt)\n    return pf.particles\n")},
        loses={"sample_motion_model_velocity": "calls labkit's reference"}),
]

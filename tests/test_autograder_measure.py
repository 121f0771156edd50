"""The speed measurement's bookkeeping (``zoo.measure``), without grading."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from zoo import subprocess_env

ROOT = Path(__file__).resolve().parents[1]

# A child that leaves a grandchild behind, which burns CPU after the child has exited
# (as a retired worker does after its fork server copy is gone).
_PROBE = r"""
import resource, subprocess, sys
from zoo import measure
adopted = measure._adopt_orphans()
burn = "import time\nend = time.process_time() + 0.3\nwhile time.process_time() < end: pass"
leave = f"import subprocess, sys; subprocess.Popen([sys.executable, '-c', {burn!r}])"
before = resource.getrusage(resource.RUSAGE_CHILDREN)
subprocess.run([sys.executable, "-c", leave], check=True)
measure._reap_orphans()
after = resource.getrusage(resource.RUSAGE_CHILDREN)
print(adopted, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
"""


def test_orphans_cpu_is_counted():
    """Is the CPU time of a descendant whose parent did not wait for it counted?"""
    run = subprocess.run([sys.executable, "-c", _PROBE], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=60, env=subprocess_env())
    adopted, cpu = run.stdout.split()
    assert adopted == "True"
    assert float(cpu) >= 0.3


def test_failed_run_is_an_error_line(tmp_path, capsys, monkeypatch):
    """Does a failing grader run end measure with exit code 2 and a message, no traceback?"""
    from zoo import measure

    def fail(*args, **kwargs):
        raise RuntimeError("python -m autograder grade failed: disk full")

    monkeypatch.setattr(measure, "time_grade", fail)
    monkeypatch.setattr(measure, "_adopt_orphans", lambda: True)  # not the test process
    assert measure.main(["--no-batch", "--no-nbgrader"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    assert "disk full" in err
    assert "Traceback" not in err

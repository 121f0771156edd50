"""Tests in a freshly built student bundle: demos and ``labkit check`` on the student's functions.

The bundle is built once (``build_bundle``) into a temporary folder and used
with its own labkit first on ``sys.path`` (``PYTHONPATH``), the packages of
this environment serving as the installed dependencies. The instructor's
solutions, copied into a folder laid out as the bundle's ``notebooks/``,
stand in for a student who finished everything.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from labkit.bundle import build_bundle
from labkit.bundle_files import DISABLED_LAB_EXTENSIONS, DISABLED_SERVER_EXTENSIONS

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = ("01_motion", "02_beam_model", "03_mapping", "04_resampling", "05_mcl")
TIMES: dict[str, float] = {}


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_bundle(tmp_path_factory.mktemp("dist"), make_zip=False)


@pytest.fixture(scope="module")
def finished(bundle: Path) -> Path:
    """A folder of the solutions in the bundle's layout (a student who wrote everything)."""
    root = bundle / "finished"
    for name in NOTEBOOKS:
        (root / name).mkdir(parents=True)
        shutil.copy2(REPO / "solutions" / name / f"{name}.ipynb", root / name)
    return root


def _labkit(bundle: Path, *args: str, cwd: Path | None = None, timeout: float = 300
            ) -> subprocess.CompletedProcess[str]:  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "LABKIT_STUDENT_DIR"}
    env.update(PYTHONPATH=str(bundle), MPLBACKEND="Agg")
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "labkit.cli", *args], cwd=cwd or bundle, env=env,
                         capture_output=True, text=True, timeout=timeout, check=False)  # fmt: skip
    TIMES[" ".join(args)] = time.perf_counter() - start
    return run


def _metrics(stdout: str) -> dict:
    return json.loads(stdout[stdout.index("\n{") + 1 :])


def test_the_bundle_is_the_student_edition(bundle: Path) -> None:
    """Does the bundle's labkit say it is the student edition, and its README give two commands?"""
    run = subprocess.run([sys.executable, "-c", "import labkit; print(labkit.__file__, "
                          "labkit.is_student_edition())"], env={**os.environ,
                         "PYTHONPATH": str(bundle)}, cwd=bundle, capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert run.stdout.split() == [str(bundle / "labkit" / "__init__.py"), "True"]
    readme = (bundle / "README.md").read_text()
    block = readme.split("## Two commands")[1].split("```sh")[1].split("```")[0]
    assert [line.split("#")[0].strip() for line in block.strip().splitlines()] == [
        "sh start.sh", ".venv/bin/labkit check"]  # fmt: skip
    start = (bundle / "start.sh").read_text()
    assert "pip install -r environment.txt" in start
    assert "labkit jupyter-setup" in start
    assert "jupyter lab notebooks" in start


@pytest.mark.parametrize(
    ("demo", "function"),
    [
        (["demo", "localize", "--out", "out/loc"], "initialize_particles_uniform"),
        (["demo", "map", "--out", "out/map"], "logit"),
        (["demo", "trials", "--seeds", "1"], "initialize_particles_uniform"),
    ],
)
def test_untouched_notebooks_stop_a_demo_with_one_line(bundle: Path, demo: list[str],
                                                      function: str) -> None:  # fmt: skip
    """Does each demo on the untouched notebooks exit 2 with one line naming what to write?"""
    run = _labkit(bundle, *demo, "--no-progress")
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith(f"labkit: error: {function} is not written yet: finish it in "
                               "notebook ")  # fmt: skip
    assert str(bundle / "notebooks") in lines[0]
    assert "internal error" not in run.stderr


def test_solutions_as_a_student_run_the_localize_demo(bundle: Path, finished: Path) -> None:
    """Does the localization demo succeed on the solutions' functions, naming their origins?"""
    run = _labkit(bundle, "demo", "localize", "--student", str(finished), "--out", "out/loc",
                  "--no-progress", "--max-scans", "120")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "graded functions used (the student's):" in run.stdout
    m = _metrics(run.stdout)
    assert m["outcome"] == "success", m
    assert m["functions"]["resample"] == str(finished / "04_resampling" / "04_resampling.ipynb")
    assert m["functions"]["beam_endpoints"].endswith("02_beam_model.ipynb")
    assert (bundle / "out" / "loc" / "snapshots.png").is_file()


def test_solutions_as_a_student_run_the_map_demo(bundle: Path, finished: Path) -> None:
    """Does the mapping demo build a map that agrees with the simulator's world?"""
    run = _labkit(bundle, "demo", "map", "--student", str(finished), "--out", "out/map",
                  "--no-progress")  # fmt: skip
    assert run.returncode == 0, run.stderr
    m = _metrics(run.stdout)
    assert m["agreement_with_truth"] > 0.97, m
    assert set(m["functions"]) >= {"bresenham", "inverse_sensor_model", "world_to_cell"}


def test_solutions_as_a_student_run_the_trials_demo(bundle: Path, finished: Path) -> None:
    """Do two seeds of the trials demo succeed on the solutions' functions?"""
    run = _labkit(bundle, "demo", "trials", "--student", str(finished), "--seeds", "2",
                  "--max-scans", "120", "--particles", "1000", "--no-progress")  # fmt: skip
    assert run.returncode == 0, run.stderr
    m = _metrics(run.stdout)
    assert m["successes"] == 2, m


def test_the_default_folder_is_the_bundles_notebooks(bundle: Path, finished: Path,
                                                      tmp_path: Path) -> None:  # fmt: skip
    """Without --student, are the bundle's notebooks/ used, from any working directory?"""
    run = _labkit(bundle, "check", "03_mapping", cwd=tmp_path)
    assert run.returncode == 1
    assert str(bundle / "notebooks" / "03_mapping" / "03_mapping.ipynb") in run.stdout


def test_labkit_check(bundle: Path, finished: Path) -> None:
    """Does labkit check fail on the untouched notebooks and pass on the solutions?"""
    run = _labkit(bundle, "check")
    assert run.returncode == 1
    assert "29 of 29 functions fail their visible checks (29 not written yet)" in run.stdout
    run = _labkit(bundle, "check", "--student", str(finished))
    assert run.returncode == 0, run.stdout + run.stderr
    assert "all 29 functions pass their visible checks" in run.stdout


def test_nbgrader_validate_lists_what_fails(bundle: Path) -> None:
    """Does nbgrader validate, on an untouched bundle notebook, not say "Success!"?"""
    env = {**os.environ, "PYTHONPATH": str(bundle), "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, "-m", "nbgrader", "validate",
                          "01_motion/01_motion.ipynb"], cwd=bundle / "notebooks", env=env,
                         capture_output=True, text=True, timeout=300, check=False)  # fmt: skip
    out = run.stdout + run.stderr
    assert "Success!" not in out
    assert "VALIDATION FAILED" in out
    assert 'check("se2_exp", se2_exp)' in out


def test_jupyter_setup_disables_the_instructor_tools(bundle: Path, tmp_path: Path) -> None:
    """After labkit jupyter-setup, are Formgrader, Create Assignment and the lists disabled?"""
    from jupyter_server.extension.config import ExtensionConfigManager

    etc = tmp_path / "etc" / "jupyter"
    nbgrader_json = Path(sys.prefix) / "etc/jupyter/jupyter_server_config.d/nbgrader.json"
    (etc / "jupyter_server_config.d").mkdir(parents=True)
    if nbgrader_json.is_file():  # as pip installs nbgrader: everything enabled
        shutil.copy2(nbgrader_json, etc / "jupyter_server_config.d")
    run = _labkit(bundle, "jupyter-setup", "--prefix", str(tmp_path))
    assert run.returncode == 0, run.stderr
    page = json.loads((etc / "labconfig" / "page_config.json").read_text())
    assert all(page["disabledExtensions"][x] for x in DISABLED_LAB_EXTENSIONS)
    assert "@jupyter/nbgrader:validate-assignment" not in page["disabledExtensions"]
    manager = ExtensionConfigManager(read_config_path=[str(etc)])
    enabled = manager.get_jpserver_extensions()
    assert not any(enabled.get(x) for x in DISABLED_SERVER_EXTENSIONS), enabled
    assert "validate_all = True" in (etc / "nbgrader_config.py").read_text()


def test_report_times() -> None:
    """(Not a check) Print how long each bundle command took, for the record."""
    for command, seconds in sorted(TIMES.items()):
        print(f"{seconds:6.1f} s  labkit {command}")

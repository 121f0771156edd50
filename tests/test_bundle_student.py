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

# One worker for the whole module: its module-scoped fixture is built once, not once per worker.
pytestmark = pytest.mark.xdist_group("bundle_student")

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
    contract = json.loads((REPO / "autograder" / "contract.json").read_text(encoding="utf-8"))
    n = len(contract["functions"])
    run = _labkit(bundle, "check")
    assert run.returncode == 1
    assert f"{n} of {n} functions fail their visible checks ({n} not written yet)" in run.stdout
    run = _labkit(bundle, "check", "--student", str(finished))
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"all {n} functions pass their visible checks" in run.stdout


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


VALIDATE_CONFIG = """
import os
from jupyter_core.paths import jupyter_config_path
from nbgrader.apps import NbGrader
from nbgrader.validator import Validator

paths = jupyter_config_path()
paths.insert(0, os.getcwd())  # as nbgrader's Validate button loads its configuration
app = NbGrader()
app.config_file_paths.append(paths)
app.load_config_file()
print(Validator(config=app.config).validate_all)
"""


def test_the_validate_button_validates_every_cell(bundle: Path) -> None:
    """Does the configuration the Validate button loads (server started in the bundle) set
    validate_all?"""
    run = subprocess.run([sys.executable, "-c", VALIDATE_CONFIG], cwd=bundle, capture_output=True,
                         text=True, check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert run.stdout.split()[-1] == "True"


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


PARTICLE_FILTER = """
import numpy as np
from labkit.demos import load_grid, load_recording
from labkit.io.recording import interpolate_poses
from labkit.mcl import FilterConfig, MCLFunctions, ParticleFilter
from labkit.student import load_functions

fns = load_functions("01_motion", "02_beam_model", "04_resampling", "05_mcl", near=FOLDER)
rec, grid = load_recording("arena_relocalization"), load_grid("arena_map")
pf = ParticleFilter(grid, FilterConfig(), np.random.default_rng(0), laser_pose=rec.laser_pose,
                    functions=MCLFunctions.from_namespace(fns))
pf.initialize_global()
odom = interpolate_poses(rec.odom, rec.scans.stamps)
truth = interpolate_poses(rec.ground_truth, rec.scans.stamps)
for k in range(60):
    if k:
        pf.predict_odometry(odom[k - 1], odom[k])
    pf.update(np.asarray(rec.scans.ranges[k], dtype=float), rec.scans.angles)
print(float(np.hypot(*(pf.estimate()[:2] - truth[59, :2]))))
"""


def test_notebook_5s_particle_filter_runs_on_student_functions(bundle: Path, finished: Path
                                                               ) -> None:  # fmt: skip
    """Does notebook 5's closing example, ParticleFilter on the student's functions, localize?"""
    code = PARTICLE_FILTER.replace("FOLDER", repr(str(finished)))
    run = subprocess.run([sys.executable, "-c", code], cwd=bundle, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(bundle)}, timeout=300,
                         check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert float(run.stdout.split()[-1]) < 0.2


def _carmen_log(path: Path) -> Path:
    """A CARMEN log of a robot driving along a 4 m x 2 m room (FLASER lines)."""
    import numpy as np

    from labkit.grid import OccupancyGrid
    from labkit.raycast import Raycaster

    data = np.zeros((40, 80), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    grid = OccupancyGrid(data, 0.05, np.zeros(3))
    angles = np.linspace(-np.pi / 2, np.pi / 2, 181)
    lines = []
    for k in range(20):
        pose = np.array([0.8 + 0.05 * k, 1.0, 0.1])
        z = Raycaster(grid, 8.0).cast(pose[None], angles)[0]
        values = " ".join(f"{v:.3f}" for v in [*z, *pose, *pose])
        lines.append(f"FLASER 181 {values} {10 + 0.2 * k:.3f} host {10 + 0.2 * k:.3f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_carmen_and_wean_readers_work_in_the_bundle(bundle: Path, finished: Path,
                                                        tmp_path: Path) -> None:  # fmt: skip
    """Do a CARMEN log (mapped with the student's functions) and a Wean log read in the bundle?"""
    log = _carmen_log(tmp_path / "room.log")
    run = _labkit(bundle, "demo", "map", "--bag", str(log), "--student", str(finished),
                  "--out", str(tmp_path / "map"), "--no-progress")  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert _metrics(run.stdout)["occupied_cells"] > 100
    wean = tmp_path / "w.log"
    ranges = " ".join(["250"] * 180)
    wean.write_text(f"O 100.0 -50.0 0.5 0.01\nL 110 -40 0.6 135 -40 0.6 {ranges} 0.03\n"
                    f"O 120.0 -30.0 0.7 0.04\nL 130 -20 0.8 155 -20 0.8 {ranges} 0.05\n")
    code = (f"from labkit.demos import load_recording; r = load_recording({str(wean)!r}); "
            "print(len(r.scans), r.scans.n_beams)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], cwd=bundle, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(bundle)}, check=False)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2", "180"]


def test_report_times() -> None:
    """(Not a check) Print how long each bundle command took, for the record."""
    for command, seconds in sorted(TIMES.items()):
        print(f"{seconds:6.1f} s  labkit {command}")

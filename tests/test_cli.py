"""Tests of the labkit command: exit codes and one-line errors on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from labkit.cli import main
from labkit.io.recording import PoseSeries, Recording, Scans


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "labkit.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def _tiny_recording() -> Recording:
    n, k = 6, 36
    stamps = np.arange(n, dtype=np.int64) * 200_000_000
    scans = Scans(stamps, np.full((n, k), 1.5, np.float32), 0.0, 2 * np.pi / k, 0.12, 3.5)
    odom = PoseSeries(stamps, np.column_stack([np.linspace(0, 0.5, n), np.zeros(n), np.zeros(n)]))
    return Recording(scans=scans, odom=odom, source="tiny")


@pytest.fixture
def good_bag(tmp_path: Path) -> Path:
    from labkit.io.bags import write_bag

    path = tmp_path / "good.bag"
    write_bag(_tiny_recording(), path, fmt="ros1")
    return path


def _assert_one_line_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0]


def test_missing_bag_is_one_line(tmp_path: Path):
    """Does a bag path that does not exist give one line naming it and exit 2?"""
    missing = tmp_path / "nope.bag"
    proc = _run("demo", "map", "--bag", str(missing), "--out", str(tmp_path / "o"))
    _assert_one_line_error(proc, "nope.bag")


def test_truncated_bag_is_one_line(tmp_path: Path, good_bag: Path):
    """Does a truncated bag give one line naming the file and exit 2?"""
    cut = tmp_path / "cut.bag"
    data = good_bag.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    proc = _run("demo", "map", "--bag", str(cut), "--out", str(tmp_path / "o"))
    _assert_one_line_error(proc, "cut.bag")


def test_bag_without_scan_topic_lists_topics(tmp_path: Path, good_bag: Path):
    """Does asking for a topic the bag lacks list the topics it has?"""
    proc = _run(
        "demo",
        "map",
        "--bag",
        str(good_bag),
        "--scan-topic",
        "/lidar",
        "--out",
        str(tmp_path / "o"),
    )
    _assert_one_line_error(proc, "/lidar", "/scan")


def test_malformed_map_is_one_line(tmp_path: Path, good_bag: Path):
    """Does a map yaml without its image give one line naming the yaml and exit 2?"""
    bad = tmp_path / "bad.yaml"
    bad.write_text("resolution: 0.05\norigin: [0, 0, 0]\n")
    proc = _run(
        "demo",
        "localize",
        "--bag",
        str(good_bag),
        "--map",
        str(bad),
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    )
    _assert_one_line_error(proc, "bad.yaml")


def test_map_demo_writes_outputs(tmp_path: Path, good_bag: Path):
    """Does `labkit demo map` on a small bag write pgm, yaml, png and metrics?"""
    out = tmp_path / "map"
    assert main(["demo", "map", "--bag", str(good_bag), "--out", str(out), "--no-progress"]) == 0
    for name in ("map.pgm", "map.yaml", "map.png", "metrics.json"):
        assert (out / name).stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scans"] == 6
    assert metrics["pose_source"] == "odometry"


def test_datasets_info_unknown_name():
    """Does `labkit datasets info` of an unknown name exit 2 with one line?"""
    proc = _run("datasets", "info", "no_such_dataset")
    _assert_one_line_error(proc, "no_such_dataset")


def test_truncated_map_image_is_one_line(tmp_path: Path, good_bag: Path):
    """Does a truncated pgm give one line (no OpenCV log line) naming the image and exit 2?"""
    from labkit.datasets import dataset_path

    yaml = dataset_path("arena_map")
    (tmp_path / yaml.name).write_text(yaml.read_text())
    pgm = yaml.with_suffix(".pgm")
    (tmp_path / pgm.name).write_bytes(pgm.read_bytes()[:100])
    proc = _run(
        "demo",
        "localize",
        "--bag",
        str(good_bag),
        "--map",
        str(tmp_path / yaml.name),
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    )
    _assert_one_line_error(proc, "arena_map.pgm")


@pytest.mark.real_data
def test_scan_only_bag_is_one_line(tmp_path: Path, shared_datasets: Path):
    """Does a bag with only /scan (the odd-index Hokuyo bag) say what is missing and exit 2?"""
    bag = shared_datasets / "odd-bags" / "laser_scan_matcher_demo.bag"
    proc = _run(
        "demo",
        "localize",
        "--bag",
        str(bag),
        "--map",
        "arena_map",
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    )
    _assert_one_line_error(proc, "neither odometry nor commanded twists")


# -- the student's functions, labkit check ------------------------------------------------
@pytest.mark.parametrize("demo", [["localize"], ["map"], ["trials", "--seeds", "1"]])
def test_student_is_refused_in_the_instructor_checkout(demo: list[str], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:  # fmt: skip
    """Is --student refused with one line pointing to the autograder (no student code runs)?"""
    assert main(["demo", *demo, "--student", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "only inside the autograder's sandbox" in err[0]
    assert "python -m autograder grade" in err[0]


def test_check_table_and_exit_status(capsys: pytest.CaptureFixture[str]) -> None:
    """Does labkit check pass on the solutions and fail on the untouched notebooks, as a table?"""
    repo = Path(__file__).resolve().parents[1]
    assert main(["check", "01_motion", "04_resampling", "--student", str(repo / "solutions")]) == 0
    out = capsys.readouterr().out
    contract = json.loads((repo / "autograder" / "contract.json").read_text(encoding="utf-8"))
    n = sum(f["notebook"] in ("01_motion", "04_resampling") for f in contract["functions"])
    assert f"all {n} functions pass their visible checks" in out
    assert main(["check", "01_motion", "--student", str(repo / "notebooks")]) == 1
    out = capsys.readouterr().out
    assert "se2_exp" in out
    m = sum(f["notebook"] == "01_motion" for f in contract["functions"])
    assert f"{m} of {m} functions fail their visible checks ({m} not written yet)" in out


def test_check_shows_the_first_failed_case(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                           ) -> None:  # fmt: skip
    """Is a wrong function listed with its passed count and its first failed case?"""
    repo = Path(__file__).resolve().parents[1]
    nb = json.loads((repo / "notebooks" / "03_mapping" / "03_mapping.ipynb").read_text())
    for cell in nb["cells"]:
        if (cell.get("metadata", {}).get("nbgrader") or {}).get("grade_id") == "logit":
            cell["source"] = "def logit(p):\n    return np.log(p)\n"
    (tmp_path / "03_mapping.ipynb").write_text(json.dumps(nb))
    assert main(["check", str(tmp_path / "03_mapping.ipynb")]) == 2  # not the checkout's own
    assert "only inside the autograder's sandbox" in capsys.readouterr().err
    from labkit.checking import check_notebooks, format_reports

    out = format_reports(check_notebooks([str(tmp_path / "03_mapping.ipynb")]))
    assert check_notebooks([str(tmp_path / "03_mapping.ipynb")])[0].ok is False
    row = next(line for line in out.splitlines() if line.strip().startswith("logit "))
    assert "/" in row
    assert "expected" in out
    assert "got" in out


def test_check_unknown_notebook_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                            ) -> None:  # fmt: skip
    """Is a notebook that is not there one line and exit 2?"""
    assert main(["check", "07_nothing", "--student", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "cannot find notebook 07_nothing" in err[0]


def test_jupyter_setup_writes_the_configs(tmp_path: Path) -> None:
    """Does labkit jupyter-setup write the lab, server and nbgrader configs under the prefix?"""
    assert main(["jupyter-setup", "--prefix", str(tmp_path)]) == 0
    etc = tmp_path / "etc" / "jupyter"
    page = json.loads((etc / "labconfig" / "page_config.json").read_text())
    assert page["disabledExtensions"]["@jupyter/nbgrader:formgrader"] is True
    assert page["disabledExtensions"]["@jupyter/nbgrader:create-assignment"] is True
    server = json.loads((etc / "jupyter_server_config.d" / "zz-labkit-student.json").read_text())
    enabled = server["ServerApp"]["jpserver_extensions"]
    assert enabled["nbgrader.server_extensions.formgrader"] is False


def test_jupyter_setup_makes_jupyterlab_save_widget_state(tmp_path: Path) -> None:
    """Does JupyterLab, reading the prefix's settings overrides, save the explorers' state?"""
    from jupyterlab_server.settings_utils import _get_overrides  # the loader LabApp uses

    assert main(["jupyter-setup", "--prefix", str(tmp_path)]) == 0
    overrides, error = _get_overrides(str(tmp_path / "share" / "jupyter" / "lab" / "settings"))
    assert error == ""
    assert overrides["@jupyter-widgets/jupyterlab-manager:plugin"]["saveState"] is True


def test_check_says_where_helpers_go(tmp_path: Path) -> None:
    """Is a helper in a cell of the student's own loaded, and one made by demo code explained?"""
    from labkit.checking import check_notebooks, format_reports

    repo = Path(__file__).resolve().parents[1]
    nb = json.loads((repo / "solutions" / "04_resampling" / "04_resampling.ipynb").read_text())
    for cell in nb["cells"]:
        if (cell.get("metadata", {}).get("nbgrader") or {}).get("grade_id") == "log_sum_exp":
            solution = "".join(cell["source"])
            cell["source"] = "def log_sum_exp(log_w):\n    return my_helper(log_w)\n"
    helper = solution.replace("def log_sum_exp(", "def my_helper(", 1)
    nb["cells"].append({"cell_type": "code", "metadata": {}, "outputs": [],
                        "execution_count": None, "source": helper})
    (tmp_path / "04_resampling.ipynb").write_text(json.dumps(nb))
    reports = {r.function: r for r in check_notebooks([str(tmp_path / "04_resampling.ipynb")])}
    assert reports["log_sum_exp"].ok, reports["log_sum_exp"].failure
    # the same helper, but bound by demo code (a call): not graded, and the table says why
    nb["cells"][-1]["source"] = helper.replace("def my_helper(", "def _impl(", 1) + \
        "\nmy_helper = dict(f=_impl)['f']\n"
    (tmp_path / "04_resampling.ipynb").write_text(json.dumps(nb))
    out = format_reports(check_notebooks([str(tmp_path / "04_resampling.ipynb")]))
    assert "raised NameError: name 'my_helper' is not defined" in out
    assert "`my_helper` is set in cell" in out
    assert "the grader runs the setup cell, the solution cells" in out


def test_check_stops_an_endless_loop(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Does a function that never returns fail its row after the time limit, and the rest run?"""
    import labkit.checking as checking

    repo = Path(__file__).resolve().parents[1]
    nb = json.loads((repo / "solutions" / "03_mapping" / "03_mapping.ipynb").read_text())
    for cell in nb["cells"]:
        if (cell.get("metadata", {}).get("nbgrader") or {}).get("grade_id") == "logit":
            cell["source"] = "def logit(p):\n    while True:\n        pass\n"
    (tmp_path / "03_mapping.ipynb").write_text(json.dumps(nb))
    monkeypatch.setattr(checking, "FUNCTION_SECONDS", 0.5)
    found = checking.check_notebooks([str(tmp_path / "03_mapping.ipynb")])
    reports = {r.function: r for r in found}
    assert "did not finish within 0.5 s" in reports["logit"].failure
    assert reports["inverse_logit"].ok

"""Honest students with ordinary habits keep full marks, or are warned before hand-in.

Each student hands in the five notebooks as a student would finish them (the
bundle's notebooks with the instructor's solution cells typed in) and
changes one ordinary habit: a helper, an import or a constant in a new cell,
the solution retyped in a new cell, a try-out line that raises, a dataclass
with type hints, magics, files renamed by an LMS, the bundle's folder handed
in whole, a zip of loose notebooks, another editor's notebook without
nbgrader metadata, heavy printing in two functions. All of them are graded
in one sandboxed batch (the grader), checked by ``labkit check`` and read by
notebook 5's loader; each must keep every point. The one habit the rule
cannot grade (a helper made by demo code, not by a definition) must fail the
notebook's own check cell before hand-in, and the grader's feedback must say
why and what to do.
"""

from __future__ import annotations

import ast
import copy
import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from nbutils import execute

from autograder.contract import load_contract
from autograder.grader import grade_batch
from autograder.supervisor import GradeConfig
from labkit.cells import graded_code
from labkit.checking import check_notebooks

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("student_habits")]

CONTRACT = load_contract()
ROOT = Path(__file__).resolve().parents[1]
TOTAL = sum(f.points for f in CONTRACT.functions)
OUTPUT_BYTES = GradeConfig.from_contract(CONTRACT).output_bytes

Notebook = dict[str, Any]


def _source(cell: dict[str, Any]) -> str:
    src = cell["source"]
    return "".join(src) if isinstance(src, list) else str(src)


def _gid(cell: dict[str, Any]) -> str:
    return str(cell.get("metadata", {}).get("nbgrader", {}).get("grade_id", ""))


def finished(name: str) -> Notebook:
    """The bundle's notebook ``name`` with the instructor's solution cells typed in."""
    student = json.loads((ROOT / "notebooks" / name / f"{name}.ipynb").read_text())
    solution = json.loads((ROOT / "solutions" / name / f"{name}.ipynb").read_text())
    typed = {_gid(c): _source(c) for c in solution["cells"]
             if c.get("metadata", {}).get("nbgrader", {}).get("solution")}
    for cell in student["cells"]:
        if _gid(cell) in typed:
            cell["source"] = typed[_gid(cell)]
    return student


def _index(nb: Notebook, grade_id: str) -> int:
    return next(i for i, c in enumerate(nb["cells"]) if _gid(c) == grade_id)


def new_cell(source: str) -> dict[str, Any]:
    """A cell made with JupyterLab's "+" button: no nbgrader metadata."""
    return {"cell_type": "code", "execution_count": None, "metadata": {}, "outputs": [],
            "source": source}


def delegate(source: str, name: str, helper: str) -> tuple[str, str]:
    """Split a solution into a helper ``helper`` (the body) and ``name`` calling it."""
    tree = ast.parse(source)
    func = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name)
    args = [a.arg for a in func.args.args]
    body = source.replace(f"def {name}(", f"def {helper}(", 1)
    call = f"def {name}({ast.unparse(func.args)}):\n    return {helper}({', '.join(args)})\n"
    return body, call


def _set(nb: Notebook, grade_id: str, source: str) -> None:
    nb["cells"][_index(nb, grade_id)]["source"] = source


def _get(nb: Notebook, grade_id: str) -> str:
    return _source(nb["cells"][_index(nb, grade_id)])


# --------------------------------------------------------------------------- the habits
def helper_new_cell(nbs: dict[str, Notebook]) -> None:
    nb = nbs["01_motion"]
    body, call = delegate(_get(nb, "se2_exp"), "se2_exp", "_ab")
    _set(nb, "se2_exp", call)
    nb["cells"].insert(_index(nb, "se2_exp"), new_cell(body))  # "+" above the function


def helper_at_the_end(nbs: dict[str, Notebook]) -> None:
    nb = nbs["01_motion"]  # used by notebook 5's mcl_step, through the loader
    name = "sample_motion_model_velocity"
    body, call = delegate(_get(nb, name), name, "_sample_twists")
    _set(nb, name, call)
    nb["cells"].append(new_cell("# my helper, written last\n" + body))


def import_in_new_cell(nbs: dict[str, Notebook]) -> None:
    nb = nbs["01_motion"]
    body, call = delegate(_get(nb, "se2_compose"), "se2_compose", "_compose")
    call = call.replace("return _compose(", "return _np.asarray(_compose(") \
        .rstrip("\n") + ")\n"
    _set(nb, "se2_compose", body + "\n\n" + call)
    nb["cells"].insert(_index(nb, "se2_compose"), new_cell("import numpy as _np\n"))


def constant_in_new_cell(nbs: dict[str, Notebook]) -> None:
    nb = nbs["04_resampling"]  # notebook 5 uses its resample
    body, call = delegate(_get(nb, "normalize_log_weights"), "normalize_log_weights", "_nlw")
    _set(nb, "normalize_log_weights", body + "\n\n" + call.replace(
        "return _nlw(", "return _ONE * _nlw("))
    nb["cells"].insert(_index(nb, "normalize_log_weights") + 1,
                       new_cell("_ONE = 1.0\nprint('a constant cell that also prints')\n"))


def retyped_in_new_cell(nbs: dict[str, Notebook]) -> None:
    nb = nbs["01_motion"]
    solution = _get(nb, "propagate")
    student = json.loads((ROOT / "notebooks/01_motion/01_motion.ipynb").read_text())
    _set(nb, "propagate", _source(student["cells"][_index(student, "propagate")]))  # the stub
    nb["cells"].insert(_index(nb, "propagate") + 1, new_cell(solution))


def try_out_line_raises(nbs: dict[str, Notebook]) -> None:
    nb = nbs["01_motion"]
    name = "sample_motion_model_velocity"
    _set(nb, name, _get(nb, name) + f"\n\n{name}(None, None, None, None, None)  # try it\n")


def dataclass_and_hints(nbs: dict[str, Notebook]) -> None:
    nb = nbs["02_beam_model"]  # notebook 5 uses scan_log_likelihood
    name = "scan_log_likelihood"
    body, call = delegate(_get(nb, name), name, "_scan_ll")
    call = call.replace("    return ", "    _Calls(1)\n    return ")
    wrapper = ("from __future__ import annotations\n\nfrom dataclasses import dataclass\n\n\n"
               "@dataclass(frozen=True)\nclass _Calls:\n    n: int = 0\n    label: str = 'x'\n\n"
               f"{body}\n\n{call}")
    _set(nb, name, wrapper)


def magics(nbs: dict[str, Notebook]) -> None:
    nb = nbs["01_motion"]
    _set(nb, "se2_exp", "%%time\n" + _get(nb, "se2_exp"))
    _set(nb, "se2_compose", _get(nb, "se2_compose") + "\n%timeit se2_compose([0, 0, 0], "
         "[1, 0, 0])\n!echo done\n")
    nb["cells"].insert(2, new_cell("%matplotlib inline\n%load_ext autoreload\n"))
    nb["cells"].insert(3, new_cell("%%bash\necho not python\n"))


def no_nbgrader_metadata(nbs: dict[str, Notebook]) -> None:
    nb = nbs["04_resampling"]  # another editor dropped every cell's metadata
    for cell in nb["cells"]:
        cell["metadata"] = {}


def heavy_printing(nbs: dict[str, Notebook]) -> None:
    nb = nbs["01_motion"]
    # each under the budget, together over it (notebook 5 runs only the first two, in mcl_step)
    chars = int(0.45 * OUTPUT_BYTES)
    for name in ("se2_exp", "se2_compose", "wheel_speeds_to_twist"):
        _set(nb, name, f"_printed_{name} = []\n\n" + _get(nb, name).replace(
            '"""\n', f'"""\n    if not _printed_{name}:\n        _printed_{name}.append(1)\n'
                     f'        print("x" * {chars})\n', 1))


def demo_made_helper(nbs: dict[str, Notebook]) -> None:
    """The one habit the rule does not grade: a helper made by running demo code."""
    nb = nbs["01_motion"]
    body, call = delegate(_get(nb, "wheel_speeds_to_twist"), "wheel_speeds_to_twist", "_impl0")
    _set(nb, "wheel_speeds_to_twist", call.replace("_impl0(", "_w2t("))
    nb["cells"].insert(_index(nb, "wheel_speeds_to_twist"),
                       new_cell(body + "\n\ndef pick(f):\n    return f\n\n_w2t = pick(_impl0)\n"))


Habit = Callable[[dict[str, Notebook]], None]
HABITS: dict[str, Habit] = {f.__name__: f for f in (
    helper_new_cell, helper_at_the_end, import_in_new_cell, constant_in_new_cell,
    retyped_in_new_cell, try_out_line_raises, dataclass_and_hints, magics,
    no_nbgrader_metadata, heavy_printing)}
LAYOUTS = ("renamed_by_lms", "bundle_folder", "zip_of_loose_notebooks")


def _write(folder: Path, nbs: dict[str, Notebook], layout: str = "flat") -> None:
    folder.mkdir(parents=True)
    for name, nb in nbs.items():
        text = json.dumps(nb, indent=1)
        if layout == "renamed_by_lms":
            alias = f"alice_{name}.ipynb" if name < "03" else f"{name} (1).ipynb"
            (folder / alias).write_text(text)
        elif layout == "bundle_folder":
            (folder / "notebooks" / name).mkdir(parents=True)
            (folder / "notebooks" / name / f"{name}.ipynb").write_text(text)
        elif layout == "zip_of_loose_notebooks":
            with zipfile.ZipFile(folder / "handin.zip", "a") as zf:
                zf.writestr(f"{name}.ipynb", text)
        else:
            (folder / f"{name}.ipynb").write_text(text)


def _finished_all() -> dict[str, Notebook]:
    return {nb: finished(nb) for nb in CONTRACT.notebooks}


@pytest.fixture(scope="module")
def batch(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Every habit, layout and the demo-made helper, graded in one sandboxed batch."""
    root = tmp_path_factory.mktemp("habits")
    base = _finished_all()
    for name, habit in {**HABITS, "demo_made_helper": demo_made_helper}.items():
        nbs = copy.deepcopy(base)
        habit(nbs)
        _write(root / "subs" / name, nbs)
    for layout in LAYOUTS:
        _write(root / "subs" / layout, copy.deepcopy(base), layout)
    grade_batch(root / "subs", root / "out", jobs=2, progress=False)
    points: dict[str, dict[str, float]] = {}
    for path in (root / "out" / "results").glob("*/*.json"):
        data = json.loads(path.read_text())
        for f in data["functions"]:
            points.setdefault(data["student"], {})[f["name"]] = f["points"]
    feedback = {p.stem: p.read_text() for p in (root / "out" / "feedback").glob("*.md")}
    return {"root": root, "points": points, "feedback": feedback}


@pytest.mark.parametrize("student", [*HABITS, *LAYOUTS])
def test_an_ordinary_habit_keeps_every_point(batch: dict[str, Any], student: str) -> None:
    """Does the grader give full marks to a correct student who changed one ordinary habit?"""
    points = batch["points"][student]
    lost = {f: p for f, p in points.items() if p < CONTRACT.function(f).points}
    assert not lost, batch["feedback"][student]
    assert sum(points.values()) == pytest.approx(TOTAL)


@pytest.mark.parametrize("student", [*HABITS, *LAYOUTS])
def test_labkit_check_agrees_with_the_grader(batch: dict[str, Any], student: str) -> None:
    """Does ``labkit check`` on the same hand-in pass every function, as the grader did?"""
    folder = batch["root"] / "subs" / student
    if student == "zip_of_loose_notebooks":
        folder = batch["root"] / "out" / "unpacked" / student
    reports = check_notebooks(folder=folder)
    assert [r for r in reports if not r.ok] == []
    assert len(reports) == len(CONTRACT.functions)


def test_a_demo_made_helper_is_explained_by_the_grader(batch: dict[str, Any]) -> None:
    """Does the feedback of the habit the rule cannot grade name the helper, its cell, the fix?"""
    points = batch["points"]["demo_made_helper"]
    assert points["wheel_speeds_to_twist"] == 0
    others = {f: p for f, p in points.items() if f != "wheel_speeds_to_twist"}
    assert all(p == CONTRACT.function(f).points for f, p in others.items())
    text = batch["feedback"]["demo_made_helper"]
    assert "`_w2t` is set in cell" in text
    assert "`_w2t = pick(_impl0)`" in text
    assert "define `_w2t` in one of those" in text


def test_the_rule_reads_definitions_not_demo_code() -> None:
    """Are a new cell's def / import / constant lines graded, and its demo lines not?"""
    nb = {"cells": [
        {"cell_type": "code", "metadata": {"nbgrader": {"grade_id": "setup", "locked": True}},
         "source": "import numpy as np\nrng = np.random.default_rng(0)\n"},
        new_cell("import math\nEPS = 1e-9\nK = np.array([1.0, 2.0])\nTWO = 2 * np.pi\n"
                 "data = read_bag(dataset_path('x'))\nplot(EPS)\nfor i in range(3):\n    pass\n"
                 "try:\n    import numba\nexcept ImportError:\n    numba = None\n"
                 "@math.cache\ndef helper(x):\n    return x\n"
                 "def demo(q=data.q):\n    return q\n"),
        {"cell_type": "code", "metadata": {"nbgrader": {"grade_id": "f", "solution": True}},
         "source": "def f(x):\n    return helper(x)\nf(1)\n"},
        {"cell_type": "code", "metadata": {"nbgrader": {"grade_id": "check_f", "locked": True}},
         "source": "def not_graded():\n    pass\n"},
        {"cell_type": "markdown", "metadata": {}, "source": "def nor_this(): pass"},
    ]}
    code = graded_code(nb)
    assert [(u.label, u.whole, u.solution) for u in code.units] == [
        ("setup", True, False), ("cell 1", False, False), ("f", True, True)]
    kept = [line for line in code.units[1].source.splitlines() if line]
    assert kept == ["import math", "EPS = 1e-9", "K = np.array([1.0, 2.0])", "TWO = 2 * np.pi",
                    "try:", "    import numba", "except ImportError:", "    numba = None",
                    "@math.cache", "def helper(x):", "    return x"]  # not demo(q=data.q)
    assert code.units[1].source.count("\n") == _source(nb["cells"][1]).count("\n")  # same lines
    assert "is set in cell 1 by `data = read_bag(dataset_path('x'))`" in \
        code.where_defined("data")
    assert code.where_defined("nowhere").startswith("no cell of the saved notebook")


def _kernel_notebook(path: Path, helper_cell: Callable[[str], str]) -> Path:
    """A notebook 1 in miniature: setup, a cell of the student's own, se2_exp, its check."""
    body, call = delegate(_get(finished("01_motion"), "se2_exp"), "se2_exp", "_ab")
    meta = {"nbgrader": {"grade_id": "se2_exp", "solution": True, "grade": False,
                         "locked": False}}
    cells = [
        {"cell_type": "code", "execution_count": None, "outputs": [],
         "metadata": {"nbgrader": {"grade_id": "setup", "locked": True, "solution": False}},
         "source": _get(finished("01_motion"), "setup")},
        new_cell(helper_cell(body)),
        {"cell_type": "code", "execution_count": None, "outputs": [], "metadata": meta,
         "source": call},
        {"cell_type": "code", "execution_count": None, "outputs": [],
         "metadata": {"nbgrader": {"grade_id": "check_se2_exp", "locked": True}},
         "source": 'check("se2_exp", se2_exp)'},
    ]
    nb = {"cells": cells, "metadata": {"kernelspec": {"name": "python3", "language": "python",
                                                      "display_name": "Python 3"}},
          "nbformat": 4, "nbformat_minor": 4}
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(nb))
    return path


def test_the_check_cell_says_what_the_grader_will_do(tmp_path: Path) -> None:
    """In a real kernel: does the check cell pass a helper the grader runs, and fail (naming the
    helper, its cell and the fix) one made by demo code, which the kernel alone has?"""
    good = execute(_kernel_notebook(tmp_path / "good" / "01_motion.ipynb", lambda body: body))
    assert good["error"] is None, good["error"]

    def made(body: str) -> str:
        body = body.replace("def _ab(", "def _impl(", 1)
        return f"{body}\n\ndef pick(f):\n    return f\n\n_ab = pick(_impl)\n"

    bad = execute(_kernel_notebook(tmp_path / "bad" / "01_motion.ipynb", made))
    error = bad["error"]
    assert error is not None
    assert error["grade_id"] == "check_se2_exp", error
    assert "se2_exp uses `_ab`, which the grader will not have" in error["stdout"]
    assert "`_ab` is set in cell 1 by `_ab = pick(_impl)`" in error["stdout"]
    assert "[pass]" in error["stdout"]  # the kernel's function itself passes its cases


def test_a_bad_zip_is_a_note_and_loses_nothing(tmp_path: Path) -> None:
    """Is a corrupt zip, or one whose members leave the folder or are not notebooks, a note
    (or skipped), while the loose notebooks beside it are still graded?"""
    from autograder.grader import unpack_zips

    student = tmp_path / "alice"
    student.mkdir()
    (student / "01_motion.ipynb").write_text(json.dumps(finished("01_motion")))
    (student / "broken.zip").write_bytes(b"PK\x03\x04 truncated")
    with zipfile.ZipFile(student / "escape.zip", "w") as zf:
        zf.writestr("../../outside.ipynb", "{}")
        zf.writestr("/abs.ipynb", "{}")
        zf.writestr("script.py", "print('not a notebook')")
        zf.writestr("02_beam_model.ipynb", json.dumps(finished("02_beam_model")))
    folder, notes = unpack_zips(student, tmp_path / "unpacked" / "alice")
    assert notes == ["broken.zip: not a readable zip (BadZipFile), not unpacked"]
    got = sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())
    assert got == ["01_motion.ipynb", "escape/02_beam_model.ipynb"]
    assert not (tmp_path / "outside.ipynb").exists()

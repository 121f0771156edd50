"""Student releases: regenerate ``notebooks/`` from ``solutions/`` and build the student bundle.

Two commands (also ``make notebooks`` and ``labkit bundle --out dist``)::

    python -m labkit.bundle notebooks            # solutions/ -> notebooks/ with nbgrader
    python -m labkit.bundle build --out dist     # dist/labkit-student/ and dist/labkit-student.zip

The bundle
----------
``labkit-student/`` holds the student notebooks, the shipped datasets, a
``pyproject.toml`` and a README, and a copy of labkit in which the body of
every graded function (listed, with the module of its reference, in
``autograder/contract.json``), every private helper or compiled kernel that
computes one, and every helper built on one, is replaced by ``raise
NotImplementedError`` naming the graded function and its notebook
(:mod:`labkit.stripping`). Signatures, docstrings, parameter dataclasses and
the other helpers stay; the autograder, the instructor solutions and any
hidden fixture are left out. The replacement is done on the source text
with the ``ast`` module's line numbers, so everything else in a module
stays byte for byte. :func:`verify_bundle` re-reads the result and proves
it from the call graph of the full reference.

Helpers that need a graded function take it as an argument (for instance
``odometry_twists(series, exp, compose)``): the notebooks and demos pass
the student's own functions in the bundle, the reference in the
instructor's checkout.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Collection, Iterable, Mapping, Sequence
from pathlib import Path

from labkit.bundle_files import write_student_files
from labkit.callgraph import CallGraph, build_call_graph
from labkit.errors import BundleError, InputError, LabkitError
from labkit.stripping import (
    is_stub,
    plan_stripping,
    strip_graded,
    strip_package,
    verify_stripped,
)

__all__ = [
    "BUNDLE_NAME",
    "REPO",
    "assignments",
    "build_bundle",
    "build_stripped_labkit",
    "generate_notebooks",
    "graded_functions",
    "is_stub",
    "main",
    "strip_graded",
    "verify_bundle",
]

#: The repository (the nbgrader course root).
REPO = Path(__file__).resolve().parents[1]
#: Folder (and zip) name of the student bundle.
BUNDLE_NAME = "labkit-student"
_CONTRACT = REPO / "autograder" / "contract.json"
_ASSIGNMENT = re.compile(r"^\d\d_[a-z0-9_]+$")
_SKIP_PARTS = {"__pycache__", ".ipynb_checkpoints", "out", ".pytest_cache"}
_SKIP_SUFFIXES = {".pyc", ".nbi", ".nbc"}
#: Written into a stripped labkit package: the graded functions it leaves to the student.
STRIPPED_MANIFEST = "stripped.json"


# -- what is graded -------------------------------------------------------------------------
def graded_functions(contract: Path | str = _CONTRACT) -> dict[str, dict[str, str]]:
    """Graded functions by reference module, from the autograder contract.

    Returns
    -------
    dict
        ``{"labkit.geometry": {"se2_exp": "01_motion", ...}, ...}``: for each
        module, its graded functions and the notebook each is written in.

    Raises
    ------
    BundleError
        If the contract is missing or malformed.
    """
    path = Path(contract)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        entries = [(f["reference"], f["name"], f["notebook"]) for f in data["functions"]]
    except (OSError, ValueError, KeyError, TypeError) as err:
        msg = f"cannot read the graded functions from {path}: {err}"
        raise BundleError(msg) from err
    out: dict[str, dict[str, str]] = {}
    for module, name, notebook in entries:
        out.setdefault(module, {})[name] = notebook
    return out


def assignments(source: Path | str = REPO / "solutions") -> list[str]:
    """List the assignments ``NN_name`` found as ``source/NN_name/NN_name.ipynb``, sorted."""
    root = Path(source)
    found = (p.name for p in root.iterdir() if _ASSIGNMENT.match(p.name))
    return sorted(n for n in found if (root / n / f"{n}.ipynb").is_file())


# -- stripping ------------------------------------------------------------------------------
# (strip_graded, is_stub: see labkit.stripping, which plans and checks what is stubbed)


# -- notebooks ------------------------------------------------------------------------------
def _nbgrader_env(db_url: str | None) -> dict[str, str]:
    env = dict(os.environ)
    # nbgrader runs the `alembic` script of its own environment to set up the gradebook
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    if db_url is not None:
        env["LABKIT_NBGRADER_DB"] = db_url
    return env


def generate_notebooks(
    out: Path | str | None = None,
    *,
    names: Sequence[str] | None = None,
    source: Path | str | None = None,
    db_url: str | None = None,
    use_db: bool = True,
) -> list[Path]:
    """Generate the student notebooks with ``nbgrader generate_assignment``.

    Parameters
    ----------
    out : path, optional
        Release folder (default ``notebooks/`` of the repository); notebook
        ``NN_name`` is written to ``out/NN_name/NN_name.ipynb``.
    names : sequence of str, optional
        Assignments to generate (default: every one in ``solutions/``).
    source : path, optional
        Source folder (default ``solutions/``).
    db_url : str, optional
        Gradebook database (default: the one of ``nbgrader_config.py``).
    use_db : bool
        Record the assignments in the gradebook (nbgrader's default); False
        runs nbgrader with ``--no-db``, which writes the same notebooks faster.

    Returns
    -------
    list of Path
        The written notebooks.

    Raises
    ------
    BundleError
        If nbgrader fails (its output is in the message).
    """
    release = Path(out) if out is not None else REPO / "notebooks"
    src = Path(source) if source is not None else REPO / "solutions"
    todo = list(names) if names is not None else assignments(src)
    written = []
    for name in todo:
        cmd = [
            sys.executable, "-m", "nbgrader", "generate_assignment", name, "--force",
            f"--CourseDirectory.source_directory={src.resolve()}",
            f"--CourseDirectory.release_directory={release.resolve()}",
            *([] if use_db else ["--no-db"]),
        ]  # fmt: skip
        run = subprocess.run(
            cmd, cwd=REPO, env=_nbgrader_env(db_url), capture_output=True, text=True, check=False
        )
        notebook = release / name / f"{name}.ipynb"
        if run.returncode != 0 or not notebook.is_file():
            msg = f"nbgrader generate_assignment {name} failed:\n{run.stdout}\n{run.stderr}"
            raise BundleError(msg)
        _normalise(notebook)
        written.append(notebook)
    return written


def _normalise(notebook: Path) -> None:
    """Strip what makes a generated notebook differ between runs (outputs, counts)."""
    nb = json.loads(notebook.read_text(encoding="utf-8"))
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
    notebook.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


# -- the bundle -----------------------------------------------------------------------------
def _copy_tree(src: Path, dst: Path) -> None:
    for path in sorted(src.rglob("*")):
        rel = path.relative_to(src)
        if set(rel.parts) & _SKIP_PARTS or path.suffix in _SKIP_SUFFIXES or path.is_dir():
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, dst / rel)


def _module_file(root: Path, module: str) -> Path:
    return root.joinpath(*module.split(".")).with_suffix(".py")


def build_stripped_labkit(dest: Path | str, *, repo: Path | str = REPO) -> Path:
    """Write the stripped labkit package, as the student bundle ships it, to ``dest/labkit/``.

    Parameters
    ----------
    dest : path
        Folder to write into; an existing ``dest/labkit/`` is replaced.
    repo : path
        Repository to take labkit and the contract from.

    Returns
    -------
    Path
        ``dest``, which can go first on ``sys.path``.

    Raises
    ------
    BundleError
        If a graded function cannot be stripped, or the result fails
        :func:`verify_bundle`.

    Notes
    -----
    What is stubbed is planned by :func:`labkit.stripping.plan_stripping`:
    the graded functions, their cores and their callers. The package also
    holds ``stripped.json``, ``{"functions": {name: notebook, ...},
    "stubbed": {"module:qualname": graded name, ...}}``: the graded
    functions it leaves to the student, and every stubbed definition;
    :func:`labkit.is_student_edition` is True when that file is beside it.
    """
    src = Path(repo)
    target = Path(dest)
    graded = graded_functions(src / "autograder" / "contract.json")
    pkg = target / "labkit"
    if pkg.exists():
        shutil.rmtree(pkg)
    _copy_tree(src / "labkit", pkg)
    # the plan and the proof read the copy before it is stripped: one snapshot of the reference
    graph = build_call_graph(target)
    plan = plan_stripping(target, graded, graph)
    strip_package(pkg, plan)
    flat = {name: nb for funcs in graded.values() for name, nb in sorted(funcs.items())}
    helpers = {node: graded_name for node, (graded_name, _) in sorted(plan.items())}
    manifest = {"functions": flat, "stubbed": helpers}
    (pkg / STRIPPED_MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    problems = verify_bundle(target, graded, reference=src, reference_graph=graph)
    if problems:
        msg = "the stripped labkit failed its checks:\n  " + "\n  ".join(problems)
        raise BundleError(msg)
    return target


def build_bundle(
    out: Path | str = REPO / "dist",
    *,
    make_zip: bool = True,
    notebooks: Path | str | None = None,
    repo: Path | str = REPO,
) -> Path:
    """Build the student bundle ``out/labkit-student/`` (and ``out/labkit-student.zip``).

    Parameters
    ----------
    out : path
        Output folder; an existing ``labkit-student`` in it is replaced.
    make_zip : bool
        Also write ``labkit-student.zip``.
    notebooks : path, optional
        Student notebooks to ship (default ``notebooks/`` of the repository,
        which a test keeps in sync with ``solutions/``).
    repo : path
        Repository to take labkit, datasets and the contract from.

    Returns
    -------
    Path
        The bundle folder.

    Raises
    ------
    BundleError
        If a graded function cannot be stripped, or the result fails
        :func:`verify_bundle`.
    """
    src = Path(repo)
    nb_dir = Path(notebooks) if notebooks is not None else src / "notebooks"
    graded = graded_functions(src / "autograder" / "contract.json")
    target = Path(out) / BUNDLE_NAME
    if target.exists():
        shutil.rmtree(target)
    target.mkdir(parents=True)
    build_stripped_labkit(target, repo=src)
    _copy_tree(nb_dir, target / "notebooks")
    _copy_tree(src / "datasets", target / "datasets")
    shutil.copy2(src / "environment.txt", target / "environment.txt")
    write_student_files(target, src, assignments(target / "notebooks"))
    problems = verify_bundle(target, graded)
    if problems:
        msg = "the student bundle failed its checks:\n  " + "\n  ".join(problems)
        raise BundleError(msg)
    if make_zip:
        _zip(target, Path(out) / f"{BUNDLE_NAME}.zip")
    return target


def _zip(folder: Path, path: Path) -> Path:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for file in sorted(p for p in folder.rglob("*") if p.is_file()):
            zf.write(file, Path(BUNDLE_NAME) / file.relative_to(folder))
    return path


# nbgrader's region markers, assembled so that this file (which ships) does not contain them
_MARKERS = tuple(
    f"{edge} {region}" for region in ("SOLUTION", "HIDDEN TESTS") for edge in ("BEGIN", "END")
)


def verify_bundle(
    root: Path | str,
    graded: Mapping[str, Mapping[str, str]] | None = None,
    *,
    reference: Path | str | None = REPO,
    reference_graph: CallGraph | None = None,
) -> list[str]:
    """List what is wrong with a bundle folder (empty when it is fit to hand out).

    Parameters
    ----------
    root : path
        The bundle (or :func:`build_stripped_labkit`'s ``dest``): holds ``labkit/``.
    graded : mapping, optional
        ``{module: {name: notebook}}`` (default: from the contract).
    reference : path or None
        Folder of the full reference labkit to prove the stripping against
        with :func:`labkit.stripping.verify_stripped` (call graph: cores and
        callers of graded functions stubbed, no copies); None skips that proof.
    reference_graph : CallGraph, optional
        The reference's call graph, when already built.

    Returns
    -------
    list of str
        One line per problem: the call-graph offenders, any graded function
        (in its module or under its name elsewhere) that is not a stub or is
        missing, an ``autograder`` or ``solutions`` folder, an nbgrader
        solution or hidden-test marker in a notebook.
    """
    base = Path(root)
    graded = graded if graded is not None else graded_functions()
    names = {n for funcs in graded.values() for n in funcs}
    problems = [f"{d}/ must not be in the bundle" for d in ("autograder", "solutions")
                if (base / d).exists()]  # fmt: skip
    for path in sorted((base / "labkit").rglob("*.py")):
        problems += _check_module(path, names)
    for module, funcs in graded.items():
        defined = _top_level_functions(_module_file(base, module))
        problems += [f"{module}.{n} is missing" for n in funcs if n not in defined]
    if reference is not None:
        problems += verify_stripped(reference, base, graded, reference_graph=reference_graph)
    for nb in sorted((base / "notebooks").rglob("*.ipynb")):
        text = nb.read_text(encoding="utf-8")
        problems += [f"{nb.name} contains {m!r}" for m in _MARKERS if m in text]
    return problems


def _top_level_functions(path: Path) -> dict[str, ast.FunctionDef | ast.AsyncFunctionDef]:
    if not path.is_file():
        return {}
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}


def _check_module(path: Path, names: Collection[str]) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return [
        f"{path.name}:{node.lineno} {node.name} is not a stub"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.name in names
        and not is_stub(node)
    ]


# -- command line ---------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    summary = (__doc__ or "").split("\n")[0]
    parser = argparse.ArgumentParser(prog="python -m labkit.bundle", description=summary)
    sub = parser.add_subparsers(dest="command", required=True)
    nb = sub.add_parser("notebooks", help="regenerate notebooks/ from solutions/ with nbgrader")
    nb.add_argument("names", nargs="*", help="assignments (default: all)")
    nb.add_argument("--out", type=Path, default=None, help="release folder (default notebooks/)")
    build = sub.add_parser("build", help="build the student bundle and its zip")
    build.add_argument("--out", type=Path, default=REPO / "dist", help="output (default dist/)")
    build.add_argument("--no-zip", action="store_true", help="do not write the zip")
    check = sub.add_parser("verify", help="check a bundle folder for solution code")
    check.add_argument("folder", type=Path)
    return parser


def main(argv: Iterable[str] | None = None) -> int:
    """Run the command line; return the exit status (2 on a labkit error)."""
    args = _parser().parse_args(None if argv is None else list(argv))
    try:
        if args.command == "notebooks":
            for path in generate_notebooks(args.out, names=args.names or None):
                print(path)
        elif args.command == "build":
            target = build_bundle(args.out, make_zip=not args.no_zip)
            print(target)
        else:
            problems = verify_bundle(args.folder)
            for p in problems:
                print(p)
            return 1 if problems else 0
    except (LabkitError, InputError) as err:
        print(f"labkit bundle: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

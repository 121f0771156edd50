"""Known outputs: built from labkit's reference implementations, stored compactly.

``python -m autograder build-fixtures`` runs every stored case of every
graded function through its reference (the same decode-and-call path as the
worker, :func:`labkit.checks.spec.run_call`) and writes

* ``autograder/fixtures/<function>.npz``: the known outputs, keys
  ``<check_id>.<k>`` for the ``k``-th call of a check;
* ``autograder/fixtures/manifest.json``: the contract version and the sha256 of
  every file, so the grader can tell which fixtures a result was graded with;
* ``labkit/checks/public_cases.json`` + ``.npz``: the public cases of the
  visible checks, with their expected values (these *are* shown to students).

Fixtures never go into the student bundle. While grading, only the
supervisor process reads them; the sandboxed worker cannot (it runs as an
unprivileged user and its audit hook refuses any file under ``autograder/``).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autograder.cases import CaseImpl, load_all
from autograder.contract import CONTRACT_PATH, Contract, load_contract
from autograder.public import PUBLIC
from labkit.checks.spec import encode, run_call

__all__ = ["FIXTURES_DIR", "PUBLIC_PATH", "build_fixtures", "build_public", "load_fixtures"]

FIXTURES_DIR = Path(__file__).with_name("fixtures")
PUBLIC_PATH = Path(__file__).resolve().parents[1] / "labkit" / "checks" / "public_cases.json"

Arrays = list[NDArray[Any]]


def reference(contract: Contract, name: str) -> Callable[..., Any]:
    """Labkit's reference implementation of graded function ``name``."""
    module = importlib.import_module(contract.function(name).reference)
    func: Callable[..., Any] = getattr(module, name)
    return func


def known_outputs(impl: CaseImpl, ref: Callable[..., Any]) -> Arrays:
    """The reference outputs of one stored case."""
    if impl.expect is not None:
        return [np.asarray(a) for a in impl.expect(impl.calls)]
    out = []
    for call in impl.calls:
        spec, arrays = encode(call.spec())
        out.append(run_call(ref, spec, arrays))
    return out


def _atomic_write(path: Path, write: Callable[[Path], None], mode: int = 0o600) -> None:
    """Write through a temporary file and rename it over ``path`` (atomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _save_npz(path: Path, arrays: dict[str, NDArray[Any]], mode: int = 0o600) -> None:
    """Deterministic npz (fixed zip timestamps), so rebuilding gives identical bytes."""

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for key in sorted(arrays):
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with zf.open(info, "w") as fh:
                    np.lib.format.write_array(fh, np.ascontiguousarray(arrays[key]),
                                              allow_pickle=False)

    _atomic_write(path, write, mode)


def build_fixtures(out_dir: Path = FIXTURES_DIR, *, only: set[str] | None = None,
                   missing: list[str] | None = None) -> dict[str, int]:
    """Build the known outputs of every graded function into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
    only : set of str, optional
        Build these functions only.
    missing : list, optional
        Receives the names whose reference module cannot be imported (they
        are skipped); without it, such a function raises ImportError.

    Returns
    -------
    dict
        Number of stored arrays per function.
    """
    contract = load_contract()
    cases = load_all()
    counts: dict[str, int] = {}
    for f in contract.functions:
        if only is not None and f.name not in only:
            continue
        try:
            ref = reference(contract, f.name)
        except (ImportError, AttributeError):
            if missing is None:
                raise
            missing.append(f.name)
            continue
        arrays: dict[str, NDArray[Any]] = {}
        for c in f.checks:
            impl = cases[(f.name, c.id)]
            if impl.store:
                for k, a in enumerate(known_outputs(impl, ref)):
                    arrays[f"{c.id}.{k}"] = a
        _save_npz(out_dir / f"{f.name}.npz", arrays)
        counts[f.name] = len(arrays)
    write_manifest(out_dir)
    return counts


def write_manifest(out_dir: Path = FIXTURES_DIR) -> None:
    """Write ``manifest.json``: the contract's and every fixture file's sha256."""
    files = {p.name: _sha256(p) for p in sorted(out_dir.glob("*.npz"))}
    data = {"contract_sha256": _sha256(CONTRACT_PATH), "files": files}
    text = json.dumps(data, indent=1, sort_keys=True) + "\n"
    _atomic_write(out_dir / "manifest.json", lambda p: _write_text(p, text))


def _write_text(path: Path, text: str) -> None:
    path.write_text(text, encoding="utf-8")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fixtures_version(fixtures_dir: Path = FIXTURES_DIR) -> str:
    """A short hash of the manifest: which contract and known outputs grade a result."""
    manifest = fixtures_dir / "manifest.json"
    data = manifest.read_bytes() if manifest.exists() else b""
    return hashlib.sha256(data + CONTRACT_PATH.read_bytes()).hexdigest()[:16]


def load_fixtures(fixtures_dir: Path = FIXTURES_DIR) -> dict[tuple[str, str], Arrays]:
    """Read every known output: ``{(function, check_id): [array per call]}``."""
    out: dict[tuple[str, str], dict[int, NDArray[Any]]] = {}
    for path in sorted(fixtures_dir.glob("*.npz")):
        with np.load(path, allow_pickle=False) as npz:
            for key in npz.files:
                check_id, _, k = key.rpartition(".")
                out.setdefault((path.stem, check_id), {})[int(k)] = npz[key]
    return {key: [v[k] for k in sorted(v)] for key, v in out.items()}


# --------------------------------------------------------------------------- public cases


def build_public(path: Path = PUBLIC_PATH, missing: list[str] | None = None) -> int:
    """Write the public cases and their expected values next to ``labkit.checks``."""
    contract = load_contract()
    arrays: list[NDArray[Any]] = []
    functions: dict[str, list[dict[str, Any]]] = {}
    for name, cases in PUBLIC.items():
        try:
            ref = reference(contract, name)
        except (ImportError, AttributeError):
            if missing is None:
                raise
            missing.append(name)
            continue
        entries = []
        for pc in cases:
            spec, arrays = encode(pc.call.spec(), arrays)
            entry: dict[str, Any] = {"id": pc.id, "description": pc.description,
                                     "hint": pc.hint, "compare": pc.compare, "call": spec}
            if pc.compare["kind"] == "within":
                assert pc.box is not None
                entry["expected"] = encode(np.array(pc.box, dtype=float), arrays)[0]
            elif pc.compare["kind"] != "raises":
                spec2, arrays2 = encode(pc.call.spec())
                entry["expected"] = encode(run_call(ref, spec2, arrays2), arrays)[0]
            entries.append(entry)
        functions[name] = entries
    text = json.dumps({"version": 1, "functions": functions}, indent=1, sort_keys=True) + "\n"
    _atomic_write(path, lambda p: _write_text(p, text), 0o644)
    _save_npz(path.with_suffix(".npz"), {f"a{i}": a for i, a in enumerate(arrays)}, 0o644)
    return sum(len(v) for v in functions.values())

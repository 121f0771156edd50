"""What crosses the nbgrader kernel's sandbox: the hidden checks' inputs in, their outputs out.

Written by the trusted side (:func:`write_inputs`, :mod:`autograder.kernel`)
and read in the sandbox (:func:`read_inputs`, :mod:`autograder.nbgrader_hook`);
the outputs go back as a :class:`HiddenTestOutputs` record in the autograded
cell's ``execute_result``, which the judge outside checks and decodes
(:func:`decode_record`, :mod:`autograder.judge`). Plain JSON and ``.npy``
arrays, no pickle; the standard library and numpy only, since the module is
copied into the sandbox beside the hook.
"""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["INPUTS_ENV", "MAX_RECORD_ARRAYS", "MAX_RECORD_BYTES", "MESSAGE_CHARS", "MIME",
           "CheckInputs", "HiddenTestOutputs", "decode_record", "read_inputs", "write_inputs"]

#: Environment variable naming the folder of hidden-test inputs inside the sandbox.
INPUTS_ENV = "LABKIT_HIDDEN_TESTS"
#: MIME type of the outputs record in the autograded cell's ``execute_result``.
MIME = "application/vnd.labkit.hidden-test-outputs+json"
#: Bounds the judge puts on a record (it comes from the untrusted kernel).
MAX_RECORD_ARRAYS = 10_000
MAX_RECORD_BYTES = 256 * 2**20
#: Characters of a message the record keeps.
MESSAGE_CHARS = 500


@dataclass(frozen=True)
class CheckInputs:
    """The calls of one hidden check (:mod:`labkit.checks.spec` call specs).

    Attributes
    ----------
    id : str
        The check's id in ``autograder/contract.json``.
    calls : list of (json_value, list of ndarray)
        One :func:`labkit.checks.spec.encode` result per call.
    expect_error : bool
        The check expects the calls to raise (so every call is made even after one raised).
    """

    id: str
    calls: list[tuple[Any, list[NDArray[Any]]]]
    expect_error: bool = False


# --------------------------------------------------------------------------- inputs file


def write_inputs(folder: Path, function: str, checks: Sequence[CheckInputs],
                 seconds: float) -> None:
    """Write ``folder/<function>.inputs.json`` and ``.inputs.npz`` (plain arrays, no pickle)."""
    arrays: dict[str, NDArray[Any]] = {}
    described = []
    for check in checks:
        calls = []
        for spec_json, call_arrays in check.calls:
            keys = []
            for arr in call_arrays:
                keys.append(f"a{len(arrays)}")
                arrays[keys[-1]] = np.ascontiguousarray(arr)
            calls.append({"spec": spec_json, "arrays": keys})
        described.append({"id": check.id, "expect_error": check.expect_error, "calls": calls})
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / f"{function}.inputs.npz", **arrays)  # type: ignore[arg-type]
    header = {"function": function, "seconds": float(seconds), "checks": described}
    (folder / f"{function}.inputs.json").write_text(json.dumps(header), encoding="utf-8")


def read_inputs(folder: Path, function: str) -> tuple[list[CheckInputs], float]:
    """Inverse of :func:`write_inputs`: the checks and the time limit per call [s]."""
    header = json.loads((folder / f"{function}.inputs.json").read_text(encoding="utf-8"))
    with np.load(folder / f"{function}.inputs.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    checks = [CheckInputs(str(c["id"]),
                          [(call["spec"], [arrays[k] for k in call["arrays"]])
                           for call in c["calls"]],
                          bool(c["expect_error"]))
              for c in header["checks"]]
    return checks, float(header["seconds"])


# --------------------------------------------------------------------------- the record


def _npy(arr: NDArray[Any]) -> str:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return base64.b64encode(buf.getvalue()).decode("ascii")


class HiddenTestOutputs:
    """What :func:`grade` returns in the sandbox: the outputs, for the judge outside.

    Its ``execute_result`` has ``text/plain`` (a line for whoever reads the
    raw notebook) and :data:`MIME`: ``{"function", "checks", "printed",
    "arrays": [base64 .npy]}``.
    """

    def __init__(self, header: Mapping[str, Any], arrays: Sequence[NDArray[Any]],
                 printed: int) -> None:
        self.record = {**header, "printed": int(printed), "arrays": [_npy(a) for a in arrays]}

    def _repr_mimebundle_(self, include: object = None,
                          exclude: object = None) -> dict[str, object]:
        text = f"outputs of {self.record['function']} for the judge outside the sandbox"
        return {"text/plain": text, MIME: self.record}

    def __repr__(self) -> str:
        return f"<HiddenTestOutputs of {self.record['function']}>"


def decode_record(data: object) -> tuple[dict[str, Any], list[NDArray[Any]], int]:
    """Check and decode a record from an untrusted kernel: ``(header, arrays, printed)``.

    Raises
    ------
    ValueError
        If it is not a record :class:`HiddenTestOutputs` writes, or exceeds the bounds.
    """
    if not isinstance(data, Mapping):
        msg = "the hidden tests' outputs are not a record"
        raise ValueError(msg)
    encoded = data.get("arrays")
    checks = data.get("checks")
    if not isinstance(encoded, list) or not isinstance(checks, list) \
            or len(encoded) > MAX_RECORD_ARRAYS \
            or sum(len(e) for e in encoded if isinstance(e, str)) > MAX_RECORD_BYTES:
        msg = "the hidden tests' outputs are malformed or too large"
        raise ValueError(msg)
    arrays = []
    for e in encoded:
        try:
            arr = np.load(io.BytesIO(base64.b64decode(str(e), validate=True)), allow_pickle=False)
        except Exception as err:
            msg = "the hidden tests' outputs hold an array that does not load"
            raise ValueError(msg) from err
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biuf":
            msg = "the hidden tests' outputs hold a non-numeric array"
            raise ValueError(msg)
        arrays.append(arr)
    printed = data.get("printed")
    header = {"function": str(data.get("function", "")),
              "checks": [c for c in checks if isinstance(c, dict)],
              "zero": str(data.get("zero") or "")[:MESSAGE_CHARS]}
    return header, arrays, printed if isinstance(printed, int) else 0

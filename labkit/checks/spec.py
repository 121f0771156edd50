"""Plain-data description of a function call, and running it (internal).

A *call spec* is JSON plus a list of raw arrays: everything a graded function
receives, written without pickles so that it can cross a process boundary to
an untrusted worker and back. Values are

* JSON scalars, strings, lists and dicts, passed as they are (an ``int``
  stays an ``int``: :func:`labkit.mapping.bresenham` wants cell indices);
* ``{"$a": i}``: the ``i``-th array of the attached list;
* ``{"$rng": seed}``: a fresh ``numpy.random.default_rng(seed)``, built by the
  receiver itself; ``{"$rng_global": [seed, global_seed]}`` the same after
  seeding numpy's global state with ``global_seed`` (a check that the
  function draws from its generator and nothing from ``np.random``);
* small labkit objects rebuilt from plain data: ``{"$grid": {...}}``
  (:class:`~labkit.grid.OccupancyGrid`), ``{"$raycaster": {...}}``,
  ``{"$field": {...}}`` (:class:`~labkit.sensor.DistanceField`),
  ``{"$beam_params": {...}}``, ``{"$lf_params": {...}}``, ``{"$ism": {...}}``
  and ``{"$mcl_params": {...}}``.

:func:`encode` turns a nested Python value (with ndarrays and the tagged
dicts above, written with the small constructors :func:`rng`, :func:`grid`,
...) into ``(json_value, arrays)``; :func:`decode` rebuilds the arguments;
:func:`run_call` calls a function on them and turns what it returns into one
plain numeric ndarray (never an object that could run code later).

Inputs modified by the call. :func:`run_call` is the one place every call of
a graded function goes through (the grader's sandboxed worker, the nbgrader
hook in the sandboxed kernel, the students' visible ``check``, the known
outputs built from the reference), so it is where a function that returns
the right values but overwrites its caller's arrays is caught, and a
student's check cell says what the grader says. Before the call it copies
every array it passes (top-level arguments, and arrays inside lists, tuples
and dicts, with those containers' lengths and keys); after the call it
compares each argument with its copy, bitwise (shape, dtype and bytes; any
NaN equals any NaN, so a NaN's payload does not matter). The copies are
taken before the call, never from the arguments afterwards, since the
function may keep a reference to them. A changed argument raises
:class:`~labkit.errors.InputModified` (a :class:`~labkit.errors.CallError`)
naming the parameter (from the function's signature, else ``argument k``)
and saying what to do (:func:`modified_message`). Generators (``{"$rng"}``),
whose state a call legitimately changes, and the small labkit objects
(grids, raycasters, parameters) are not compared: no graded function's
contract lets it change an array it is given, and only arrays and containers
of arrays are compared. The worker carries the verdict out of the sandbox as
the error reply of the call, with the argument's name (``"argument"``);
:mod:`autograder.scoring` turns it into the lost check's message with the
same :func:`modified_message`.
"""

from __future__ import annotations

import contextlib
import importlib
import inspect
import signal
import threading
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import FrameType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit.errors import CallError, InputModified

__all__ = [
    "CallTimedOut",
    "time_limit",
    "describe_error",
    "CallError",
    "InputModified",
    "beam_params",
    "decode",
    "encode",
    "field",
    "grid",
    "ism",
    "lf_params",
    "mcl_params",
    "modified_message",
    "plain_output",
    "raycaster",
    "rng",
    "rng_global",
    "run_call",
]

#: Largest output accepted from a graded function (elements).
MAX_OUTPUT_ELEMENTS = 5_000_000

_OBJECTS: dict[str, tuple[str, str]] = {
    "$beam_params": ("labkit.sensor", "BeamModelParams"),
    "$lf_params": ("labkit.sensor", "LikelihoodFieldParams"),
    "$ism": ("labkit.mapping", "InverseSensorModel"),
}




# --------------------------------------------------------------------------- constructors


def rng(seed: int) -> dict[str, Any]:
    """Spec of ``numpy.random.default_rng(seed)``."""
    return {"$rng": int(seed)}


def rng_global(seed: int, global_seed: int) -> dict[str, Any]:
    """Spec of ``numpy.random.default_rng(seed)``, decoded after ``np.random.seed(global_seed)``."""
    return {"$rng_global": [int(seed), int(global_seed)]}


def grid(data: Any, resolution: float, origin: Any = (0.0, 0.0, 0.0)) -> dict[str, Any]:
    """Spec of an :class:`~labkit.grid.OccupancyGrid` (``data`` int8 ``(H, W)``)."""
    return {
        "$grid": {
            "data": np.asarray(data, dtype=np.int8),
            "resolution": float(resolution),
            "origin": [float(v) for v in origin],
        }
    }


def raycaster(grid_spec: dict[str, Any], max_range: float) -> dict[str, Any]:
    """Spec of a :class:`~labkit.raycast.Raycaster` on a grid spec."""
    return {"$raycaster": {"grid": grid_spec, "max_range": float(max_range)}}


def field(grid_spec: dict[str, Any], max_distance: float = 2.0) -> dict[str, Any]:
    """Spec of a :class:`~labkit.sensor.DistanceField` on a grid spec."""
    return {"$field": {"grid": grid_spec, "max_distance": float(max_distance)}}


def beam_params(**kw: float) -> dict[str, Any]:
    """Spec of :class:`~labkit.sensor.BeamModelParams` (keywords as in the class)."""
    return {"$beam_params": {k: float(v) for k, v in kw.items()}}


def lf_params(**kw: float) -> dict[str, Any]:
    """Spec of :class:`~labkit.sensor.LikelihoodFieldParams`."""
    return {"$lf_params": {k: float(v) for k, v in kw.items()}}


def ism(**kw: float) -> dict[str, Any]:
    """Spec of :class:`~labkit.mapping.InverseSensorModel`."""
    return {"$ism": {k: float(v) for k, v in kw.items()}}


def mcl_params(motion_cov: Any, beam: dict[str, Any], sensor_offset: Any) -> dict[str, Any]:
    """Spec of :class:`~labkit.mcl.MCLParams`."""
    return {
        "$mcl_params": {
            "motion_cov": np.asarray(motion_cov, dtype=np.float64),
            "beam": beam,
            "sensor_offset": np.asarray(sensor_offset, dtype=np.float64),
        }
    }


# --------------------------------------------------------------------------- encode / decode


def encode(value: Any, arrays: list[NDArray[Any]] | None = None) -> tuple[Any, list[NDArray[Any]]]:
    """Split a nested value into JSON-able data and a list of arrays.

    Parameters
    ----------
    value : nested dict / list / tuple / scalar / ndarray
    arrays : list of ndarray, optional
        Arrays already collected (appended to).

    Returns
    -------
    (json_value, arrays)
        ``json_value`` refers to arrays as ``{"$a": index}``.

    Examples
    --------
    >>> data, arrays = encode({"x": np.zeros(2), "n": 3})
    >>> data, len(arrays)
    ({'x': {'$a': 0}, 'n': 3}, 1)
    """
    out = [] if arrays is None else arrays
    return _encode(value, out), out


def _encode(value: Any, arrays: list[NDArray[Any]]) -> Any:
    if isinstance(value, np.ndarray):
        arrays.append(np.ascontiguousarray(value))
        return {"$a": len(arrays) - 1}
    if isinstance(value, dict):
        return {str(k): _encode(v, arrays) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_encode(v, arrays) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, bool | int | float | str):
        return value
    msg = f"cannot encode a {type(value).__name__} in a call spec"
    raise TypeError(msg)


def decode(value: Any, arrays: list[NDArray[Any]]) -> Any:
    """Rebuild arguments from :func:`encode`'s output (fresh, writeable copies)."""
    if isinstance(value, list):
        return [decode(v, arrays) for v in value]
    if not isinstance(value, dict):
        return value
    if len(value) == 1:
        (tag, body), = value.items()
        if tag.startswith("$"):
            return _decode_tagged(tag, body, arrays)
    return {k: decode(v, arrays) for k, v in value.items()}


def _decode_tagged(tag: str, body: Any, arrays: list[NDArray[Any]]) -> Any:
    if tag == "$a":
        return np.array(arrays[int(body)], copy=True)
    if tag == "$rng":
        return np.random.default_rng(int(body))
    if tag == "$rng_global":
        seed, global_seed = (int(v) for v in body)
        np.random.seed(global_seed)  # noqa: NPY002 - the state a function must not depend on
        return np.random.default_rng(seed)
    if tag == "$grid":
        from labkit.grid import OccupancyGrid

        b = decode(body, arrays)
        return OccupancyGrid(b["data"], b["resolution"], np.asarray(b["origin"], dtype=float))
    if tag == "$raycaster":
        from labkit.raycast import Raycaster

        b = decode(body, arrays)
        return Raycaster(b["grid"], b["max_range"])
    if tag == "$field":
        from labkit.sensor import DistanceField

        b = decode(body, arrays)
        return DistanceField(b["grid"], max_distance=b["max_distance"])
    if tag == "$mcl_params":
        from labkit.mcl import MCLParams

        b = decode(body, arrays)
        return MCLParams(b["motion_cov"], b["beam"], b["sensor_offset"])
    if tag in _OBJECTS:
        module, name = _OBJECTS[tag]
        cls = getattr(importlib.import_module(module), name)
        return cls(**decode(body, arrays))
    msg = f"unknown tag {tag!r} in a call spec"
    raise ValueError(msg)


# --------------------------------------------------------------------------- calling


def plain_output(result: Any) -> NDArray[Any]:
    """Return a graded function's result as one plain numeric ndarray.

    Raises
    ------
    CallError
        If the result is None, not numeric (objects, strings, complex,
        structured) or too large.
    """
    if result is None:
        msg = "returned None (is a `return` statement missing?)"
        raise CallError(msg)
    try:
        arr = np.array(result, copy=True)
    except Exception as err:  # a student's object may raise anything here
        msg = f"returned a {type(result).__name__} that is not convertible to an array ({err})"
        raise CallError(msg) from err
    if type(arr) is not np.ndarray:
        arr = np.asarray(arr).view(np.ndarray).copy()
    if arr.dtype.kind not in "biuf":
        msg = f"returned {type(result).__name__} of dtype {arr.dtype}, expected numbers"
        raise CallError(msg)
    if arr.size > MAX_OUTPUT_ELEMENTS:
        msg = f"returned {arr.size} elements (more than {MAX_OUTPUT_ELEMENTS})"
        raise CallError(msg)
    return np.ascontiguousarray(arr)


def modified_message(argument: str) -> str:
    """What the feedback says about a call that changed its argument ``argument``.

    Parameters
    ----------
    argument : str
        The parameter's name (an identifier) or ``"argument k"``.

    Examples
    --------
    >>> modified_message("x").split(":")[0]
    "modified its argument `x` (the caller's array)"
    """
    name = argument if argument.isidentifier() else "x"
    return (f"modified its argument `{argument}` (the caller's array): a function must leave "
            f"its inputs as they were; copy it first, e.g. `{name} = np.array({name}, "
            f"dtype=float)`, and change the copy")


@dataclass(frozen=True)
class _Before:
    """An argument as it was before a call: an array's copy, or a container's elements.

    ``array`` is the copy of an array argument. A list, tuple or dict keeps its
    ``keys`` (dicts; ``None`` for a sequence), its ``items`` themselves (an
    element replaced by another object is a change) and ``inner``, the
    :class:`_Before` of each element (``None`` where nothing is compared).
    """

    array: NDArray[Any] | None = None
    keys: tuple[Any, ...] | None = None
    items: tuple[Any, ...] = ()
    inner: tuple[_Before | None, ...] = ()


def _before(value: Any) -> _Before | None:
    """What to compare ``value`` with after the call; ``None`` for scalars, strings, objects."""
    if isinstance(value, np.ndarray):
        return _Before(array=np.array(value, copy=True))
    if isinstance(value, list | tuple):
        return _Before(items=tuple(value), inner=tuple(_before(v) for v in value))
    if isinstance(value, dict):
        return _Before(keys=tuple(value), items=tuple(value.values()),
                       inner=tuple(_before(v) for v in value.values()))
    return None  # immutable (None, numbers, strings), a generator or a labkit object


def _same_array(before: NDArray[Any], after: NDArray[Any]) -> bool:
    """Bitwise equal (shape, dtype, bytes), any NaN equal to any NaN."""
    if after.shape != before.shape or after.dtype != before.dtype:
        return False
    if before.dtype.kind in "fc":
        nan_b, nan_a = np.isnan(before), np.isnan(after)
        if not np.array_equal(nan_b, nan_a):
            return False
        before, after = np.where(nan_b, 0, before), np.where(nan_a, 0, after)
    return bool(before.tobytes() == after.tobytes())


def _unchanged(before: _Before | None, after: Any) -> bool:
    """Whether ``after`` (an argument after the call) is still what ``before`` recorded."""
    if before is None:
        return True
    if before.array is not None:
        return isinstance(after, np.ndarray) and _same_array(before.array, after)
    if before.keys is not None:
        if not isinstance(after, dict) or tuple(after) != before.keys:
            return False
        now = tuple(after.values())
    elif isinstance(after, list | tuple):
        now = tuple(after)
    else:
        return False
    return len(now) == len(before.items) and all(
        a is b and _unchanged(inner, a)
        for a, b, inner in zip(now, before.items, before.inner, strict=True))


def _parameter_names(func: Callable[..., Any], n_args: int) -> list[str]:
    """The names of the first ``n_args`` positional parameters of ``func`` (``argument k`` else)."""
    names = [f"argument {k + 1}" for k in range(n_args)]
    try:
        params = list(inspect.signature(func).parameters.values())
    except Exception:  # noqa: BLE001 - a builtin or an odd callable: numbered names
        return names
    for k, p in enumerate(params[:n_args]):
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD):
            names[k] = p.name
        else:
            break
    return names


def run_call(func: Callable[..., Any], spec: Any, arrays: list[NDArray[Any]]) -> NDArray[Any]:
    """Decode ``spec`` (``{"args", "kwargs"}``), call ``func``, return a plain array.

    Raises
    ------
    InputModified
        If the call changed an array it was given (see the module docstring).
    CallError
        If the result is not a plain numeric array (:func:`plain_output`).
    """
    args = decode(spec.get("args", []), arrays)
    kwargs = decode(spec.get("kwargs", {}), arrays)
    before_args = [_before(a) for a in args]  # copies taken before: func may keep its inputs
    before_kwargs = {k: _before(v) for k, v in kwargs.items()}
    result = func(*args, **kwargs)
    for k, (before, arg) in enumerate(zip(before_args, args, strict=True)):
        if not _unchanged(before, arg):
            name = _parameter_names(func, len(args))[k]
            raise InputModified(name, modified_message(name))
    for key, before in before_kwargs.items():
        if not _unchanged(before, kwargs[key]):
            raise InputModified(key, modified_message(key))
    return plain_output(result)


#: Characters of an error's message an outcome keeps.
ERROR_MESSAGE_CHARS = 500


def describe_error(err: BaseException, where_prefix: str = "") -> dict[str, Any]:
    """The outcome of a call (or cell) that raised, as both graders send it out of the sandbox.

    ``{"ok": False, "error_type", "message", "mro", "where"}``, and ``"argument"``
    for :class:`~labkit.errors.InputModified`. ``where`` is the innermost frame
    whose file name starts with ``where_prefix`` (empty: not looked for). The
    exception is the student's: its ``__str__`` may raise, and nothing here may.
    """
    where = ""
    if where_prefix:
        try:
            for frame, lineno in traceback.walk_tb(err.__traceback__):
                fname = frame.f_code.co_filename
                if fname.startswith(where_prefix):
                    where = f"line {lineno} of {fname.strip('<>')}, in {frame.f_code.co_name}"
        except BaseException:  # noqa: BLE001, S110 - the location is a nicety
            pass
    try:
        message = str(err)[:ERROR_MESSAGE_CHARS]
    except BaseException:  # noqa: BLE001 - an exception whose __str__ fails
        message = "(message unavailable)"
    out: dict[str, Any] = {"ok": False, "error_type": type(err).__name__, "message": message,
                           "mro": [c.__name__ for c in type(err).__mro__], "where": where}
    if isinstance(err, InputModified):  # right or not, it changed its caller's array
        out["argument"] = str(err.argument)[:100]
    return out


class CallTimedOut(BaseException):  # noqa: N818 - raised into student code by the timer
    """A call ran past its :func:`time_limit` (not an ``Exception`` student code can catch)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`CallTimedOut` into the code under it after ``seconds`` of wall-clock time.

    ``SIGALRM``, so in the main thread only; elsewhere (or without
    ``setitimer``) it does nothing. Used by ``labkit check`` and by the
    nbgrader hook in its kernel; the batch grader's deadlines are the
    sandbox's CPU time instead (:mod:`autograder.cgroups`).
    """
    if not hasattr(signal, "setitimer") or threading.current_thread() is not \
            threading.main_thread():  # fmt: skip
        yield
        return

    def fire(signum: int, frame: FrameType | None) -> None:
        raise CallTimedOut

    previous = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)

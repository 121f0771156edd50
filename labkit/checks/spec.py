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
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit.errors import CallError

__all__ = [
    "CallError",
    "beam_params",
    "decode",
    "encode",
    "field",
    "grid",
    "ism",
    "lf_params",
    "mcl_params",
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


def run_call(func: Callable[..., Any], spec: Any, arrays: list[NDArray[Any]]) -> NDArray[Any]:
    """Decode ``spec`` (``{"args", "kwargs"}``), call ``func``, return a plain array."""
    args = decode(spec.get("args", []), arrays)
    kwargs = decode(spec.get("kwargs", {}), arrays)
    return plain_output(func(*args, **kwargs))

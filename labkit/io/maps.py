"""ROS map_server maps: an image (pgm, png) plus a yaml file, in all three modes.

The yaml keys are those of map_server: ``image`` (relative to the yaml's
folder unless absolute), ``resolution`` [m / pixel], ``origin`` ``[x, y, yaw]``
(pose of the lower-left pixel), ``negate`` (0 / 1), ``occupied_thresh``,
``free_thresh`` and the optional ``mode`` (``trinary`` by default).

Loading follows ROS 2 ``nav2_map_server`` (``map_io.cpp``) pixel by pixel:

* ``shade`` is the mean of the colour channels divided by the maximum value
  (255 for 8-bit images); in trinary mode an alpha channel (opacity) is
  averaged in as a fourth channel. ``occ = 1 - shade``, or ``shade`` when
  ``negate`` is set; for a grey 8-bit map ``occ = (255 - v) / 255``, computed
  as that exact quotient (as ROS 1 does), so that a level exactly on a
  threshold is treated as a tie (nav2's ``1.0 - shade`` can round it across).
* **trinary**: ``occ > occupied_thresh`` -> 100, ``occ < free_thresh`` -> 0,
  otherwise -1.
* **scale**: a pixel that is not fully opaque -> -1; then as trinary, except
  that values in between become ``rint(100 (occ - free) / (occupied - free))``.
* **raw**: ``round(255 shade)`` if it lies in 0..100, else -1 (``negate`` is
  ignored, as in nav2; ROS 1 applied it and kept values above 100).

Saving writes what map_saver writes for a trinary map (occupied 0, free 254,
unknown 205, with nav2's integer thresholds ``v <= rint(100 free_thresh)``
free and ``v >= rint(100 occupied_thresh)`` occupied). For the scale and raw
modes the pixels are chosen so that the loader above gives back exactly the
saved values; scale needs transparency for unknown cells and is written as
PNG. :func:`save_map` checks that property on every save and refuses
settings under which map_server would read something else: for example a
``free_thresh`` of 0.25 (nav2's saver default) turns map_saver's unknown grey
205 (``occ = 0.196``) into *free* space, a known pitfall of ROS 2 maps.

Rows: the image stores its top row first, the grid keeps row 0 at the origin
(see :mod:`labkit.grid`); images are flipped on load and on save.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from labkit.errors import InputError, MapFormatError
from labkit.grid import OccupancyGrid

__all__ = [
    "MODES",
    "MapMetadata",
    "image_to_occupancy",
    "load_map",
    "load_map_with_metadata",
    "occupancy_to_image",
    "read_map_yaml",
    "save_map",
]

MODES = ("trinary", "scale", "raw")
_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
# map_saver's trinary pixels
_OCCUPIED_PIXEL, _FREE_PIXEL, _UNKNOWN_PIXEL = 0, 254, 205

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class MapMetadata:
    """The contents of a map_server yaml file, checked.

    Parameters
    ----------
    yaml_path : Path
        The yaml file itself.
    image_path : Path
        The image, resolved against the yaml's folder.
    resolution : float [m / pixel]
    origin : (float, float, float) [m, m, rad]
        Pose of the lower-left pixel.
    negate : bool
    occupied_thresh, free_thresh : float in [0, 1]
    mode : str
        One of ``"trinary"``, ``"scale"``, ``"raw"``.
    """

    yaml_path: Path
    image_path: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str = "trinary"


# --------------------------------------------------------------------------- yaml


def _yaml_problem(err: yaml.YAMLError) -> str:
    """One line for a YAML parser error: ``line L, column C: what was wrong``.

    PyYAML's own message spans four lines (context, the offending line
    quoted with a caret, the problem); only its position and problem are kept.
    """
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None) or str(err).splitlines()[0]
    context = getattr(err, "context", None)
    what = f"{problem} ({context})" if context else str(problem)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return f"{where}{what}".replace("\n", " ")


def read_map_yaml(yaml_path: PathLike) -> MapMetadata:
    """Read and check a map_server yaml file (the image is not opened).

    Parameters
    ----------
    yaml_path : str or path-like

    Returns
    -------
    MapMetadata

    Raises
    ------
    MapFormatError
        If the file is missing or not valid YAML, a required key is missing, or
        a value is wrong (non-positive resolution, origin not three numbers,
        thresholds outside ``0 <= free_thresh <= occupied_thresh <= 1``,
        unknown mode); the message names the file and the key.
    """
    path = Path(yaml_path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        msg = f"map yaml {str(path)!r} not found"
        raise MapFormatError(msg) from err
    except yaml.YAMLError as err:
        msg = f"{path}: {_yaml_problem(err)}"
        raise MapFormatError(msg) from err
    except (OSError, UnicodeDecodeError) as err:
        msg = f"map yaml {str(path)!r} cannot be parsed: {err}"
        raise MapFormatError(msg) from err
    if not isinstance(doc, dict):
        msg = f"map yaml {str(path)!r} must be a mapping of keys, got {type(doc).__name__}"
        raise MapFormatError(msg)
    missing = [k for k in _REQUIRED if k not in doc]
    if missing:
        msg = f"map yaml {str(path)!r} lacks the key(s) {', '.join(map(repr, missing))}"
        raise MapFormatError(msg)
    meta = MapMetadata(
        yaml_path=path,
        image_path=_image_path(path, doc["image"]),
        resolution=_number(path, doc, "resolution", positive=True),
        origin=_origin(path, doc["origin"]),
        negate=_negate(path, doc["negate"]),
        occupied_thresh=_number(path, doc, "occupied_thresh"),
        free_thresh=_number(path, doc, "free_thresh"),
        mode=_mode(path, doc.get("mode", "trinary")),
    )
    _check_thresholds(meta.occupied_thresh, meta.free_thresh, meta.mode, MapFormatError, path)
    return meta


def _bad(path: Path, key: str, expected: str, value: Any) -> MapFormatError:
    return MapFormatError(f"map yaml {str(path)!r}: key {key!r} must be {expected}, got {value!r}")


def _image_path(path: Path, value: Any) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise _bad(path, "image", "a non-empty file name", value)
    image = Path(value)
    return image if image.is_absolute() else path.parent / image


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _number(path: Path, doc: dict[str, Any], key: str, *, positive: bool = False) -> float:
    value = doc[key]
    if not _is_number(value) or (positive and value <= 0):
        raise _bad(path, key, "a positive number" if positive else "a finite number", value)
    return float(value)


def _origin(path: Path, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3 or not all(map(_is_number, value)):
        raise _bad(path, "origin", "three numbers [x, y, yaw]", value)
    return (float(value[0]), float(value[1]), float(value[2]))


def _negate(path: Path, value: Any) -> bool:
    if not isinstance(value, int):  # bool is an int: true / false are accepted, as in nav2
        raise _bad(path, "negate", "0 or 1", value)
    return bool(value)


def _mode(path: Path, value: Any) -> str:
    if value not in MODES:
        raise _bad(path, "mode", f"one of {', '.join(MODES)}", value)
    return str(value)


def _check_thresholds(
    occupied: float, free: float, mode: str, error: type[Exception], where: Any
) -> None:
    ok = 0.0 <= free <= occupied <= 1.0 and (mode != "scale" or free < occupied)
    if not ok:
        msg = (
            f"{where!s}: need 0 <= free_thresh <= occupied_thresh <= 1 (strictly below in "
            f"scale mode), got free_thresh={free!r}, occupied_thresh={occupied!r}"
        )
        raise error(msg)


# --------------------------------------------------------------------------- pixels


def image_to_occupancy(
    image: Any,
    mode: str = "trinary",
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> NDArray[np.int8]:
    """Occupancy values map_server publishes for an image (image row order, no flip).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like of uint8 or uint16
        Grey, grey + alpha, BGR or BGRA pixels (as ``cv2.imread`` returns them).
    mode : {"trinary", "scale", "raw"}
    negate : bool
    occupied_thresh, free_thresh : float in [0, 1]

    Returns
    -------
    (H, W) ndarray of int8
        -1 unknown, else 0..100; row 0 is the image's *top* row.

    Raises
    ------
    InputError
        On an unsupported pixel type or channel count, an unknown mode or bad
        thresholds.

    References
    ----------
    ROS 2 nav2_map_server ``loadMapFromFile`` (see the module docstring).

    Examples
    --------
    >>> image_to_occupancy(np.array([[0, 205, 254]], np.uint8)).tolist()
    [[100, -1, 0]]
    """
    color, alpha, top = _split_channels(image)
    if mode not in MODES:
        msg = f"mode must be one of {MODES}, got {mode!r}"
        raise InputError(msg)
    _check_thresholds(float(occupied_thresh), float(free_thresh), mode, InputError, "image")
    o, f = float(occupied_thresh), float(free_thresh)
    total, n = color.sum(axis=-1), 3.0  # sums of integers: exact in float64
    if mode == "trinary" and alpha is not None:  # nav2 averages opacity in as a channel
        total, n = total + alpha, 4.0
    if mode == "raw":
        value = np.floor(total * 255.0 / (n * top) + 0.5)  # round(255 shade), half up
        return np.where((value >= 0) & (value <= 100), value, -1).astype(np.int8)
    occ = total / (n * top) if negate else (n * top - total) / (n * top)
    out = np.full(occ.shape, -1, dtype=np.int8)
    if mode == "scale":
        between = (occ >= f) & (occ <= o)
        out[between] = np.rint((occ[between] - f) / (o - f) * 100.0).astype(np.int8)
    out[occ > o] = 100
    out[occ < f] = 0
    if mode == "scale" and alpha is not None:
        out[alpha != top] = -1  # not fully opaque: unknown
    return out


def _split_channels(image: Any) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, float]:
    """``(H, W, 3)`` colour, ``(H, W)`` alpha or None, and the maximum pixel value."""
    img = np.asarray(image)
    if img.dtype not in (np.uint8, np.uint16):
        msg = f"image pixels must be uint8 or uint16, got {img.dtype}"
        raise InputError(msg)
    top = float(np.iinfo(img.dtype).max)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[2] not in (1, 2, 3, 4) or img.shape[0] * img.shape[1] == 0:
        msg = f"image must be (H, W) or (H, W, 1..4) and non-empty, got shape {img.shape}"
        raise InputError(msg)
    pixels = img.astype(np.float64)
    alpha = pixels[..., -1] if img.shape[2] in (2, 4) else None
    color = pixels[..., :3] if img.shape[2] >= 3 else np.repeat(pixels[..., :1], 3, axis=-1)
    return color, alpha, top


def _trinary_classes(data: NDArray[Any], o: float, f: float) -> NDArray[np.int8]:
    """map_saver's classes of values: 0 free, 100 occupied, -1 unknown (free tested first)."""
    known = (data >= 0) & (data <= 100)
    out = np.full(data.shape, -1, dtype=np.int8)
    out[known & (data >= round(o * 100))] = 100  # nav2: rint(100 occupied_thresh) <= v
    out[known & (data <= round(f * 100))] = 0  # nav2: v <= rint(100 free_thresh), tested first
    return out


def occupancy_to_image(
    data: Any,
    mode: str = "trinary",
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> NDArray[np.uint8]:
    """Pixels to store occupancy values in (image row order, no flip).

    Parameters
    ----------
    data : (H, W) array_like of int
        -1 (or anything outside 0..100) unknown, else 0..100.
    mode : {"trinary", "scale", "raw"}
    negate : bool
        Invert the grey levels (not allowed with ``raw``, which nav2 and ROS 1
        read differently).
    occupied_thresh, free_thresh : float in [0, 1]

    Returns
    -------
    (H, W) ndarray of uint8, or (H, W, 4) BGRA for ``scale``
        trinary: map_saver's 0 occupied, 254 free, 205 unknown; scale: 254 for
        0, 0 for 100, values in between spread over ``(free, occupied)`` so that
        :func:`image_to_occupancy` gives them back, unknown transparent; raw:
        the value itself, 255 unknown.

    Raises
    ------
    InputError
        On a non-2-D input, an unknown mode, ``negate`` with ``raw`` or bad thresholds.

    Examples
    --------
    >>> occupancy_to_image(np.array([[100, -1, 0]])).tolist()
    [[0, 205, 254]]
    """
    d = np.asarray(data)
    if d.ndim != 2 or not np.issubdtype(d.dtype, np.integer):
        msg = f"data must be an (H, W) integer array, got {d.dtype} of shape {d.shape}"
        raise InputError(msg)
    if mode not in MODES:
        msg = f"mode must be one of {MODES}, got {mode!r}"
        raise InputError(msg)
    if mode == "raw" and negate:
        msg = "negate cannot be used with mode 'raw' (nav2 ignores it, ROS 1 applies it)"
        raise InputError(msg)
    o, f = float(occupied_thresh), float(free_thresh)
    _check_thresholds(o, f, mode, InputError, "occupancy_to_image")
    known = (d >= 0) & (d <= 100)
    if mode == "raw":
        return np.where(known, d, 255).astype(np.uint8)
    if mode == "trinary":
        cls = _trinary_classes(d, o, f)
        grey = np.where(
            cls == 0, _FREE_PIXEL, np.where(cls == 100, _OCCUPIED_PIXEL, _UNKNOWN_PIXEL)
        )
        return (255 - grey if negate else grey).astype(np.uint8)
    occ = f + d / 100.0 * (o - f)  # the inverse of the scale rule, rounded to a pixel
    grey = np.rint(255.0 * (1.0 - occ))
    grey = np.where(d == 0, _FREE_PIXEL, np.where(d == 100, _OCCUPIED_PIXEL, grey))
    grey = np.where(known, grey, _UNKNOWN_PIXEL)
    grey = 255 - grey if negate else grey
    alpha = np.where(known, 255, 0)
    return np.stack([grey, grey, grey, alpha], axis=-1).astype(np.uint8)


# --------------------------------------------------------------------------- files


def load_map_with_metadata(yaml_path: PathLike) -> tuple[OccupancyGrid, MapMetadata]:
    """Load a map_server map as map_server would publish it, with its yaml contents.

    Parameters
    ----------
    yaml_path : str or path-like

    Returns
    -------
    grid : OccupancyGrid
        ``(H, W)`` int8 with row 0 at the origin (the image's bottom row).
    metadata : MapMetadata

    Raises
    ------
    MapFormatError
        If the yaml is missing or wrong (see :func:`read_map_yaml`), or the
        image is missing or unreadable; the message names the file.

    References
    ----------
    ROS 2 nav2_map_server ``map_io.cpp``; ROS 1 map_server ``image_loader.cpp``.
    """
    meta = read_map_yaml(yaml_path)
    image = _read_image(meta)
    try:
        data = image_to_occupancy(
            image, meta.mode, meta.negate, meta.occupied_thresh, meta.free_thresh
        )
    except InputError as err:
        msg = f"map image {str(meta.image_path)!r} (from {str(meta.yaml_path)!r}): {err}"
        raise MapFormatError(msg) from err
    origin = np.array(meta.origin, dtype=np.float64)
    return OccupancyGrid(data[::-1], meta.resolution, origin), meta


def load_map(yaml_path: PathLike) -> OccupancyGrid:
    """Load a map_server map (yaml + image) as map_server would publish it.

    See :func:`load_map_with_metadata`, which also returns the yaml contents.

    Examples
    --------
    >>> import tempfile
    >>> grid = OccupancyGrid(np.array([[0, 100], [-1, 0]], np.int8), 0.05)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     back = load_map(save_map(grid, Path(tmp) / "room.yaml"))
    >>> back.data.tolist(), back.resolution
    ([[0, 100], [-1, 0]], 0.05)
    """
    return load_map_with_metadata(yaml_path)[0]


def _read_image(meta: MapMetadata) -> NDArray[Any]:
    where = f"map image {str(meta.image_path)!r} (key 'image' of {str(meta.yaml_path)!r})"
    if not meta.image_path.is_file():
        msg = f"{where} not found"
        raise MapFormatError(msg)
    try:
        image = _imread_quietly(meta.image_path)
    except cv2.error as err:
        msg = f"{where} cannot be read: {err}"
        raise MapFormatError(msg) from err
    if image is None or image.size == 0:
        msg = f"{where} cannot be read as an image"
        raise MapFormatError(msg)
    return np.asarray(image)


def save_map(
    grid: OccupancyGrid,
    yaml_path: PathLike,
    mode: str = "trinary",
    image_name: str | None = None,
    *,
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> Path:
    """Save a grid as a map_server map: an image next to a yaml file.

    Parameters
    ----------
    grid : OccupancyGrid
    yaml_path : str or path-like
        The yaml file to write; its folder is created if needed.
    mode : {"trinary", "scale", "raw"}
        trinary keeps only occupied / free / unknown (map_saver's output);
        scale and raw keep every value 0..100.
    image_name : str, optional
        A bare file name ending in ``.pgm`` or ``.png``, written next to the
        yaml; default: the yaml's stem with ``.pgm`` (``.png`` for scale, which
        needs transparency).
    negate : bool
        Store inverted grey levels (``negate: 1``); not with ``raw``.
    occupied_thresh, free_thresh : float
        Written to the yaml and used to classify values in trinary mode.

    Returns
    -------
    Path
        The yaml file written.

    Raises
    ------
    InputError
        On a bad mode, image name or thresholds, or if map_server would not
        read back the saved map (trinary: the trinary view of the grid; scale
        and raw: the grid itself), e.g. trinary with ``free_thresh > 50 / 255``.
    MapFormatError
        If a file cannot be written.
    """
    if not isinstance(grid, OccupancyGrid):
        msg = f"grid must be an OccupancyGrid, got {type(grid).__name__}"
        raise InputError(msg)
    path = Path(yaml_path)
    name = _image_name(path, mode, image_name)
    pixels = occupancy_to_image(grid.data[::-1], mode, negate, occupied_thresh, free_thresh)
    _check_read_back(grid, pixels, mode, negate, occupied_thresh, free_thresh)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_image(path.parent / name, pixels)
    doc = {
        "image": name,
        "mode": mode,
        "resolution": float(grid.resolution),
        "origin": [float(v) for v in grid.origin],
        "negate": int(bool(negate)),
        "occupied_thresh": float(occupied_thresh),
        "free_thresh": float(free_thresh),
    }
    try:
        path.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    except OSError as err:
        msg = f"cannot write map yaml {str(path)!r}: {err}"
        raise MapFormatError(msg) from err
    return path


def _image_name(path: Path, mode: str, image_name: str | None) -> str:
    if mode not in MODES:
        msg = f"mode must be one of {MODES}, got {mode!r}"
        raise InputError(msg)
    name = image_name or path.stem + (".png" if mode == "scale" else ".pgm")
    suffix = Path(name).suffix.lower()
    if Path(name).name != name or suffix not in (".pgm", ".png"):
        msg = f"image_name must be a bare file name ending in .pgm or .png, got {image_name!r}"
        raise InputError(msg)
    if mode == "scale" and suffix != ".png":
        msg = f"mode 'scale' needs transparency for unknown cells: use a .png, got {name!r}"
        raise InputError(msg)
    return name


def _check_read_back(
    grid: OccupancyGrid, pixels: NDArray[np.uint8], mode: str, negate: bool, o: float, f: float
) -> None:
    """Refuse to save what map_server would read back differently."""
    expected = _trinary_classes(grid.data, o, f) if mode == "trinary" else grid.data
    back = image_to_occupancy(pixels, mode, negate, o, f)[::-1]
    if not np.array_equal(back, expected):
        bad = int(np.count_nonzero(back != expected))
        msg = (
            f"map_server would read {bad} cell(s) of this {mode} map differently with "
            f"occupied_thresh={o!r}, free_thresh={f!r} (e.g. free_thresh > 50/255 turns "
            "unknown grey into free)"
        )
        raise InputError(msg)


def _write_image(path: Path, pixels: NDArray[np.uint8]) -> None:
    try:
        if path.suffix.lower() == ".pgm":  # binary P5, as map_saver writes it
            h, w = pixels.shape[:2]
            path.write_bytes(f"P5\n{w} {h}\n255\n".encode("ascii") + pixels.tobytes())
        elif not cv2.imwrite(str(path), pixels):
            msg = f"cannot write map image {str(path)!r}"
            raise MapFormatError(msg)
    except (OSError, cv2.error) as err:
        msg = f"cannot write map image {str(path)!r}: {err}"
        raise MapFormatError(msg) from err


def _imread_quietly(path: Path) -> Any:
    """``cv2.imread(path, IMREAD_UNCHANGED)`` without OpenCV's own log line on a bad file.

    OpenCV logs decoding errors to stderr itself; labkit reports them once,
    as a :class:`MapFormatError` naming the file, so its log is silenced for
    the call and restored after.
    """
    log = cv2.utils.logging
    level = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_SILENT)
    try:
        return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    finally:
        log.setLogLevel(level)

"""Reading a demo's inputs: a recording (bag, log or shipped dataset) and a map."""

from __future__ import annotations

import functools
import gzip
import inspect
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

from labkit import datasets
from labkit.errors import InputError, LabkitError
from labkit.grid import OccupancyGrid
from labkit.io.recording import Recording

__all__ = ["load_grid", "load_recording", "reader_needs_compose", "resolve_input"]

Compose = Callable[..., object]


def resolve_input(path_or_name: str | Path) -> Path:
    """A path as given, or the file of the shipped dataset of that name.

    Raises
    ------
    InputError
        If it is neither an existing path nor a shipped dataset.
    """
    p = Path(path_or_name)
    if p.exists():
        return p
    if str(path_or_name) in {d["name"] for d in datasets.list_datasets()}:
        return datasets.dataset_path(str(path_or_name))
    msg = f"no such file, folder or shipped dataset: {str(path_or_name)!r}"
    raise InputError(msg)


def _log_kind(path: Path) -> str:
    """``"wean"`` or ``"carmen"``, from the first informative lines of a text log."""
    try:
        f: IO[str]
        with (gzip.open(path, "rt", errors="replace") if path.suffix == ".gz"
              else path.open(errors="replace")) as f:  # fmt: skip
            for _, line in zip(range(2000), f, strict=False):
                head = line.split(maxsplit=1)[:1]
                if head and head[0] in ("FLASER", "ROBOTLASER1", "ODOM"):
                    return "carmen"
                if head and head[0] in ("O", "L"):
                    return "wean"
    except (OSError, EOFError, UnicodeError) as err:
        msg = f"{path}: cannot read log: {err}"
        raise LabkitError(msg) from err
    msg = f"{path}: neither a CMU Wean Hall log (O/L lines) nor a CARMEN log (FLASER lines)"
    raise LabkitError(msg)


def _with_compose(reader: Callable[..., Recording], se2_compose: Compose | None
                  ) -> Callable[..., Recording]:  # fmt: skip
    """Hand the reader the graded ``se2_compose`` when it takes one.

    The reader's parameter may be called ``se2_compose`` or ``compose``; when
    none is given and the reader requires one, labkit's is handed.
    """
    params = inspect.signature(reader).parameters
    name = next((n for n in ("se2_compose", "compose") if n in params), None)
    if name is None:
        return reader
    if se2_compose is None:
        if params[name].default is not inspect.Parameter.empty:
            return reader
        from labkit.demos.sources import reference_function

        se2_compose = reference_function("se2_compose")
    kwargs = {name: se2_compose}

    def read(path: Path) -> Recording:
        return reader(path, **kwargs)

    return read


def load_recording(bag: str | Path, topics: Mapping[str, str | None] | None = None, *,
                   se2_compose: Compose | None = None) -> Recording:  # fmt: skip
    """Read a recording: ROS 1 / ROS 2 bag, Wean or CARMEN log, or a shipped dataset name.

    Parameters
    ----------
    bag : str or Path
    topics : mapping, optional
        ``scan_topic``, ``odom_topic``, ``cmd_topic``, ``ground_truth_topic``
        overrides for bags (None values keep the defaults).
    se2_compose : callable, optional
        The graded pose composition, for the readers that need one (the
        CARMEN reader puts the laser's poses into the base frame with it);
        the reader's default (labkit's reference) when None.

    Raises
    ------
    LabkitError
        ``BagReadError``, ``TopicNotFoundError``, ``LogFormatError`` or
        ``InputError`` with the file named.
    """
    path = resolve_input(bag)
    reader = _reader(path)
    from labkit.io.bags import read_bag

    if reader is read_bag:
        kwargs: dict[str, Any] = {k: v for k, v in (topics or {}).items() if v is not None}
        reader = functools.partial(read_bag, **kwargs)
    return _with_compose(reader, se2_compose)(path)


def load_grid(map_path: str | Path) -> OccupancyGrid:
    """Read a map_server yaml (any mode) or a CMU Wean ``.dat`` / ``.dat.gz`` map."""
    path = resolve_input(map_path)
    if path.name.lower().endswith((".dat", ".dat.gz")):
        from labkit.io.logs import read_wean_map

        return read_wean_map(path)
    from labkit.io.maps import load_map

    return load_map(path)


def _reader(path: Path) -> Callable[..., Recording]:
    """The reader of a recording file (a log reader or the bag reader)."""
    name = path.name.lower()
    if name.endswith((".log", ".log.gz", ".txt", ".txt.gz")) or (
        name.endswith(".gz") and not name.endswith(".bag.gz")
    ):
        from labkit.io import logs

        return logs.read_wean_log if _log_kind(path) == "wean" else logs.read_carmen_log
    from labkit.io.bags import read_bag

    return read_bag


def reader_needs_compose(bag: str | Path) -> bool:
    """Whether the reader of ``bag`` takes the graded ``se2_compose`` (or ``compose``) argument."""
    params = inspect.signature(_reader(resolve_input(bag))).parameters
    return "se2_compose" in params or "compose" in params

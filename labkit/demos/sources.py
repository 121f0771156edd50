"""Where a demo's graded functions come from: the reference, or the student's notebooks.

Every graded function a demo calls goes through one record: an
:class:`labkit.mcl.MCLFunctions` for localization, a
:class:`labkit.demos.mapping.MappingFunctions` for mapping, and the
``se2_compose`` handed to the readers that need one. :func:`function_source`
decides where they come from:

* in the student edition of labkit (the bundle), from the student's
  notebooks: ``--student DIR``, else ``$LABKIT_STUDENT_DIR``, else the
  bundle's ``notebooks/`` folder, else the working directory;
* in the instructor's checkout, from labkit's reference; ``--student`` is
  refused there, because a submission's code runs only inside the
  autograder's sandbox.

A :class:`FunctionSource` hands out the functions a demo needs, the
student's each wrapped so that an exception raised inside the student's
code comes out as one line naming the function and its notebook (a
:class:`~labkit.errors.StudentCodeError`), and says where each came from
(:meth:`FunctionSource.table`).
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import labkit
from labkit.errors import LabkitError, StubFunctionError, StudentCodeError
from labkit.grid import OccupancyGrid
from labkit.student import default_student_dir, graded_notebooks, load_functions

__all__ = [
    "REFERENCE_MODULES",
    "FunctionSource",
    "ReferenceMapper",
    "default_student_dir",
    "function_source",
    "reference_attribute",
    "reference_function",
]

Function = Callable[..., object]

#: The module of labkit's reference of each graded function a demo may call.
REFERENCE_MODULES: dict[str, str] = {
    "se2_compose": "labkit.geometry",
    "sample_motion_model_velocity": "labkit.motion",
    "sample_motion_model_odometry": "labkit.motion",
    "beam_endpoints": "labkit.sensor",
    "scan_log_likelihood": "labkit.sensor",
    "likelihood_field_log_likelihood": "labkit.sensor",
    "logit": "labkit.mapping",
    "inverse_logit": "labkit.mapping",
    "world_to_cell": "labkit.mapping",
    "bresenham": "labkit.mapping",
    "inverse_sensor_model": "labkit.mapping",
    "update_log_odds": "labkit.mapping",
    "to_trinary": "labkit.mapping",
    "normalize_log_weights": "labkit.resampling",
    "effective_sample_size": "labkit.resampling",
    "resample": "labkit.resampling",
    "initialize_particles_uniform": "labkit.mcl",
    "estimate_pose": "labkit.mcl",
    "augmented_mcl_update": "labkit.mcl",
    "random_particle_count": "labkit.mcl",
    "inject_random_particles": "labkit.mcl",
}


def reference_function(name: str) -> Function:
    """Labkit's reference of graded function ``name`` (a stub in the student edition).

    Raises
    ------
    KeyError
        If ``name`` is not one of :data:`REFERENCE_MODULES`.
    """
    module = importlib.import_module(REFERENCE_MODULES[name])
    func: Function = getattr(module, name)
    return func


def reference_attribute(module: str, name: str) -> object:
    """An attribute of one of labkit's reference modules, looked up when asked for.

    The map demo takes the reference's compiled ``OccupancyMapper`` this way
    when it runs on the reference (a stub in the student edition, which
    never asks for it).
    """
    value: object = getattr(importlib.import_module(module), name)
    return value


class ReferenceMapper:
    """labkit's compiled :class:`labkit.mapping.OccupancyMapper`, with FunctionMapper's methods.

    The reference's side of the mapping seam: the same map as a
    :class:`labkit.demos.mapping.FunctionMapper` on the reference functions,
    about a hundred times faster, used when a map is built on the reference
    (in the student edition it is a stub and is never asked for).
    """

    def __init__(self, shape: tuple[int, int], resolution: float, origin: Any, max_range: float,
                 ism: object) -> None:  # fmt: skip
        factory = reference_attribute("labkit.mapping", "OccupancyMapper")
        assert callable(factory)
        self._mapper = factory(shape, resolution, origin, max_range, ism=ism)

    def add_scan(self, pose: Any, ranges: Any, angles: Any, sensor_offset: Any = (0.0, 0.0, 0.0),
                 range_min: float = 0.0) -> None:  # fmt: skip
        """Integrate one scan taken at the known base pose ``pose`` (3,) [m, m, rad]."""
        self._mapper.integrate(pose, ranges, angles, sensor_offset, range_min)

    def trinary_grid(self, occupied_thresh: float = 0.65, free_thresh: float = 0.196
                     ) -> OccupancyGrid:  # fmt: skip
        """The trinary map as an OccupancyGrid."""
        grid: OccupancyGrid = self._mapper.to_grid(occupied_thresh, free_thresh)
        return grid


def _guard(name: str, func: Function, origin: Path) -> Function:
    """``func`` with the student's exceptions turned into one line naming it."""

    @functools.wraps(func)
    def call(*args: object, **kwargs: object) -> object:
        try:
            return func(*args, **kwargs)
        except LabkitError:
            raise
        except NotImplementedError as err:
            why = str(err).splitlines()[0] if str(err) else "NotImplementedError"
            msg = f"{name} (notebook {origin.stem}) needs something not written yet: {why}"
            raise StubFunctionError(msg) from err
        except Exception as err:
            first = str(err).splitlines()[0] if str(err) else ""
            msg = f"your {name} (notebook {origin.stem}, {origin}) raised {type(err).__name__}"
            msg = f"{msg}: {first}" if first else msg
            if isinstance(err, NameError):
                msg += (" (only the setup and solution cells are loaded: define helpers in the "
                        "function's own cell)")  # fmt: skip
            raise StudentCodeError(msg) from err

    return call


class FunctionSource:
    """The graded functions a demo runs on, and where each came from.

    Parameters
    ----------
    student_dir : path, optional
        Folder of the student's notebooks; None for labkit's reference.
    report : callable, optional
        Called with one line per function as it is first taken (its name
        and where it came from), after a heading line; the command line
        prints them, so the list shows before a long run starts.

    Notes
    -----
    The student's notebooks are loaded when a function of theirs is first
    taken (:meth:`take`), so a demo loads only the notebooks it needs.
    """

    def __init__(self, student_dir: Path | str | None = None, *,
                 report: Callable[[str], object] | None = None) -> None:  # fmt: skip
        self.student_dir = None if student_dir is None else Path(student_dir)
        self.origins: dict[str, str] = {}
        self._report = report

    def _record(self, name: str, origin: str) -> None:
        if name in self.origins:
            return
        if self._report is not None and not self.origins:
            whose = "the student's" if self.is_student else "labkit's reference"
            self._report(f"graded functions used ({whose}):")
        self.origins[name] = origin
        if self._report is not None:
            self._report(f"  {name:<32} {origin}")

    @property
    def is_student(self) -> bool:
        """Whether these are the student's functions."""
        return self.student_dir is not None

    def take(self, *names: str) -> dict[str, Function]:
        """The student's functions ``names`` (guarded), or ``{}`` for the reference.

        Records where each came from in :attr:`origins`.

        Raises
        ------
        StubFunctionError, StudentCodeError
            For the first function in ``names`` not written (or not loading).
        """
        wanted = list(dict.fromkeys(names))
        if self.student_dir is None:
            for n in wanted:
                self._record(n, f"reference ({REFERENCE_MODULES.get(n, 'labkit')})")
            return {}
        home = graded_notebooks()
        notebooks = sorted({home[n] for n in wanted if n in home})
        student = load_functions(*notebooks, near=self.student_dir)
        student.require(*wanted)
        for n in wanted:
            self._record(n, str(student.origin(n)))
        return {n: _guard(n, student[n], student.origin(n)) for n in wanted}

    def get(self, name: str) -> Function:
        """The function ``name``: the student's, or the reference."""
        taken = self.take(name)
        return taken[name] if name in taken else reference_function(name)

    def table(self) -> str:
        """One line per function taken: its name and where it came from."""
        width = max((len(n) for n in self.origins), default=0)
        return "\n".join(f"  {n:<{width}}  {o}" for n, o in self.origins.items())


def function_source(student_dir: str | Path | None, *,
                    report: Callable[[str], object] | None = None) -> FunctionSource:  # fmt: skip
    """Where a demo takes its functions from, by the policy of the module docstring.

    Parameters
    ----------
    student_dir : path or None
        ``--student DIR``.
    report : callable, optional
        See :class:`FunctionSource`.

    Raises
    ------
    StudentCodeError
        ``--student`` in the instructor's checkout, or no such folder.
    """
    if not labkit.is_student_edition():
        if student_dir is not None:
            msg = (
                "--student runs a student's code, which in the instructor's checkout runs only "
                "inside the autograder's sandbox: grade it with `python -m autograder grade "
                f"{student_dir} --out grades/`"
            )
            raise StudentCodeError(msg)
        return FunctionSource(report=report)
    folder = Path(student_dir) if student_dir is not None else default_student_dir()
    if not folder.is_dir():
        msg = f"--student {folder}: no such folder"
        raise StudentCodeError(msg)
    return FunctionSource(folder, report=report)

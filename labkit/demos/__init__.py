"""The demos behind ``labkit demo``: mapping and global relocalization on recordings.

Design
------
A demo is three steps, each a function of its own so notebooks and tests can
call them one at a time:

1. *load* (:mod:`labkit.demos.loading`): :func:`load_recording` reads a ROS 1
   bag, a ROS 2 bag folder, a CMU Wean Hall or CARMEN log, or a shipped
   dataset by name; :func:`load_grid` reads a map_server yaml or a Wean
   ``.dat`` map.
2. *run*: :func:`localize` (:mod:`labkit.demos.localization`) runs
   :class:`labkit.mcl.ParticleFilter` over every scan and returns a
   :class:`LocalizationRun`; :func:`build_map` (:mod:`labkit.demos.mapping`)
   integrates every scan at known poses.
3. *report*: :func:`localization_metrics` turns a run into numbers
   (convergence, errors against ground truth, the scan fit, the clusters of
   the final cloud and whether the run is ambiguous), and
   :mod:`labkit.demos.outputs` and the ``run_*`` functions
   (:mod:`labkit.demos.commands`) write PNG, GIF, JSON and maps.

Every graded function a demo calls comes through one seam: an
:class:`labkit.mcl.MCLFunctions`, a :class:`MappingFunctions`, or the
``se2_compose`` handed to a reader; a :class:`FunctionSource`
(:mod:`labkit.demos.sources`) fills them with labkit's reference or with
the student's own functions, loaded from the student's notebooks.
"""

from labkit.demos.commands import (
    DEFAULT_BAG,
    DEFAULT_MAP,
    MISMATCH_FIT,
    localization_needs,
    run_localize_demo,
    run_trials,
)
from labkit.demos.loading import load_grid, load_recording, reader_needs_compose, resolve_input
from labkit.demos.localization import (
    AMBIGUOUS_RATIO,
    CONVERGED_FIT,
    HEADING_TOL,
    POSITION_TOL,
    Cluster,
    LocalizationRun,
    kidnap_index,
    localization_metrics,
    localize,
    particle_clusters,
    pose_errors,
    scan_fit,
)
from labkit.demos.mapping import (
    FunctionMapper,
    MappingFunctions,
    build_map,
    default_use_range,
    integrate_recording,
    run_map_demo,
)
from labkit.demos.outputs import write_localization_outputs
from labkit.demos.sources import FunctionSource, default_student_dir, function_source
from labkit.errors import MapMismatchError

__all__ = [
    "AMBIGUOUS_RATIO",
    "CONVERGED_FIT",
    "DEFAULT_BAG",
    "DEFAULT_MAP",
    "HEADING_TOL",
    "MISMATCH_FIT",
    "POSITION_TOL",
    "Cluster",
    "FunctionMapper",
    "FunctionSource",
    "LocalizationRun",
    "MapMismatchError",
    "MappingFunctions",
    "build_map",
    "default_student_dir",
    "default_use_range",
    "function_source",
    "integrate_recording",
    "kidnap_index",
    "load_grid",
    "load_recording",
    "localization_metrics",
    "localization_needs",
    "localize",
    "particle_clusters",
    "pose_errors",
    "reader_needs_compose",
    "resolve_input",
    "run_localize_demo",
    "run_map_demo",
    "run_trials",
    "scan_fit",
    "write_localization_outputs",
]

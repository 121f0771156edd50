"""labkit: reference package of a course kit for probabilistic mobile robotics.

Subpackages and modules
-----------------------
geometry    SE(2) exponential map, composition, angle wrapping
motion      velocity and odometry motion models, differential drive
raycast     expected ranges on an occupancy grid (fast and exact)
sensor      beam mixture model, likelihood field, EM parameter fit
mapping     log-odds occupancy mapping with known poses
resampling  log-sum-exp, normalisation, ESS, resamplers
mcl         Monte Carlo localization (augmented MCL)
grid        the OccupancyGrid type and the [row, col] convention
io          map_server maps, ROS bags, CMU / CARMEN text logs
sim         a TurtleBot3 Burger simulator that records bags
plotting    figures (the only module importing matplotlib)
demos, cli  the ``labkit`` command
bundle      the student bundle; stripping and callgraph: what its labkit leaves out
            (graded functions, their cores, their callers) and the proof of it
"""

from pathlib import Path

from labkit.errors import LabkitError
from labkit.grid import OccupancyGrid

__all__ = ["LabkitError", "OccupancyGrid", "__version__", "is_student_edition"]
__version__ = "0.1.0"


def is_student_edition() -> bool:
    """Tell whether this labkit is the student edition (graded functions stripped).

    True when ``stripped.json``, written by
    :func:`labkit.bundle.build_stripped_labkit`, lies beside this file.
    """
    return Path(__file__).with_name("stripped.json").is_file()

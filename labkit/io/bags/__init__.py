"""Read and write ROS 1 bags and ROS 2 bags (sqlite3, mcap) without ROS.

This is the only subpackage of labkit that imports :mod:`rosbags`. It turns a
bag into a :class:`labkit.io.recording.Recording` and back: :mod:`.sources`
opens a bag as a stream of messages, :mod:`.reading` gathers them into a
recording, :mod:`.writing` writes one, :mod:`.topics` names what both use.

What is read
------------
``/scan``
    ``sensor_msgs/LaserScan``. ``K = len(ranges)`` and the beam angles are
    ``angle_min + k * angle_increment``; ``angle_max`` is only checked for
    gross disagreement (more than ``max(2, K / 100)`` beams), since drivers
    round it differently (Gazebo's ``0.017493`` rad increment is not
    ``2 pi / 360``). Ranges stay raw ``float32``. Every scan of a topic must
    have the same beam count and geometry (:class:`ScanFormatError` naming
    topic and message index otherwise).
``/odom``
    ``nav_msgs/Odometry``: pose -> ``[x, y, yaw]``, twist ->
    ``[linear.x, linear.y, angular.z]``. If every twist in the bag is exactly
    zero while the robot moves, the driver does not fill them and ``twists``
    is None (use :func:`labkit.io.recording.odometry_twists`).
``/cmd_vel``
    ``geometry_msgs/Twist`` (stamped with the bag's receive time) or
    ``TwistStamped``.
ground truth
    ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped`` or
    ``nav_msgs/Odometry``.
``/tf``, ``/tf_static``
    The laser's pose in the base frame is the chain of transforms from the
    base frame to the scan's ``frame_id`` (``base_footprint -> base_link ->
    base_scan`` on a TurtleBot3), composed in 3-D and projected to
    ``[x, y, yaw]``. Static transforms win; a transform found only on
    ``/tf`` (a ROS 1 ``static_transform_publisher``, as on the Neato) is
    taken from its first message.

Time
----
Stamps are integer nanoseconds. With ``clock="header"`` (default) every
stamped message keeps its ``header.stamp``, the time of measurement, and
series are sorted by it. A headerless ``Twist`` gets its receive time; when
the header clock and the bag clock differ by more than a second (a Gazebo
bag stamps headers with simulation time), the median offset between the two
clocks on the scan topic is added, so that commands land on the header
clock. ``clock="bag"`` uses receive times for everything.

Errors
------
Every failure to read becomes a :class:`labkit.errors.BagReadError` that names
the file: a missing path, a file that is not a bag, a truncated or corrupt
bag, and anything rosbags raises (including bare ``AssertionError``). A
ROS 1 bag whose index rosbags cannot parse (rosbags 0.11.9 asserts on some
nonstandard index records) is read again by a plain record walker, which
refuses any record that does not fit. A missing scan topic raises
:class:`labkit.errors.TopicNotFoundError` listing the topics the bag has.

Writing
-------
:func:`write_bag` writes what a TurtleBot3 Burger records: ``/scan``,
``/odom``, ``/cmd_vel``, ``/tf`` (``odom -> base_footprint``), ``/tf_static``
(``base_footprint -> base_link -> base_scan``, latched in ROS 1, transient
local in ROS 2) and the ground truth as ``PoseStamped`` in ``map``. Messages
are written in a fixed order (time, then topic), so the same recording gives
the same bytes.
"""

from labkit.io.bags.reading import read_bag
from labkit.io.bags.sources import list_topics
from labkit.io.bags.topics import (
    BAG_FORMATS,
    CMD_TOPIC,
    GROUND_TRUTH_TOPIC,
    ODOM_TOPIC,
    SCAN_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
)
from labkit.io.bags.writing import write_bag

__all__ = [
    "BAG_FORMATS",
    "CMD_TOPIC",
    "GROUND_TRUTH_TOPIC",
    "ODOM_TOPIC",
    "SCAN_TOPIC",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "list_topics",
    "read_bag",
    "write_bag",
]

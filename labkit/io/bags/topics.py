"""Topic names, message types and the time constants shared by the bag reader and writer."""

from __future__ import annotations

from typing import Any, Literal

SCAN_TOPIC = "/scan"
ODOM_TOPIC = "/odom"
CMD_TOPIC = "/cmd_vel"
GROUND_TRUTH_TOPIC = "/ground_truth/pose"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
BAG_FORMATS = ("ros1", "sqlite3", "mcap")

_SCAN_TYPES = ("sensor_msgs/msg/LaserScan",)
_ODOM_TYPES = ("nav_msgs/msg/Odometry",)
_CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
_GT_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)
_TF_TYPE = "tf2_msgs/msg/TFMessage"
_TF_MSGDEF = "geometry_msgs/TransformStamped[] transforms\n"
_CLOCK_MISMATCH_NS = 1_000_000_000
_NS = 1_000_000_000

Clock = Literal["header", "bag"]
Message = tuple[str, str, int, Any]  # topic, msgtype, receive time [ns], message

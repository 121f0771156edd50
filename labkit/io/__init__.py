"""Reading and writing robot data: maps, bags, text logs.

Submodules (import the one you need; this package imports none of them, so
that ``rosbags`` is only loaded when a bag is read):

maps       ROS map_server maps (pgm / png + yaml), all three modes
bags       ROS 1 and ROS 2 bags (the only module importing rosbags)
logs       CMU Wean Hall and CARMEN text logs
recording  the in-memory types ``Scans``, ``PoseSeries``, ``Recording``
"""

__all__: list[str] = []

"""spheroplat_ros: control software for a two-motor spherical motion platform.

``spheroplat_ros.core`` is the pure core (numpy, scipy, python-can; never rclpy).
``spheroplat_ros.nodes`` holds the thin ROS 2 nodes over it; ``spheroplat_ros.cli``
the ``spheroplat`` command-line tool.
"""

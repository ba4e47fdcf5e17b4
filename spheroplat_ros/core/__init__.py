"""Pure core of spheroplat_ros: kinematics, synthesis, cueing, CAN protocol.

Nothing under this package imports rclpy (a test enforces it), so every algorithm
can be tested, benchmarked and reused without ROS.
"""

"""Pictures of runs: the run plot and the 3D animation (matplotlib; no ROS)."""

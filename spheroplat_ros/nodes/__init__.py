"""Thin ROS 2 nodes: each turns messages into calls of the core and publishes results."""

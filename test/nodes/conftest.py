"""Fixtures for the in-process node tests."""

import pytest
import rclpy
from rclpy.context import Context


@pytest.fixture
def context():
    """A private rclpy context: the node test's DDS participants live and die with it."""
    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)

"""A node's parameters from their specs: declared with descriptors, checked when set.

Each node lists the groups of :class:`~spheroplat_ros.core.parameters.ParameterSpec` it
reads (``PARAMETERS``, by name) and hands them to :func:`declare`, which declares each one
with its value from ``config/platform.yaml`` and a descriptor: the description with its
unit, read-only, and the spec's bounds as a FloatingPointRange or IntegerRange (so rclpy
itself refuses a value out of range, an override at start-up included). Its
on-set-parameters callback begins with :func:`check`, which refuses what the specs
refuse (NaN and inf, a value not among the choices, an empty string) and says why;
nothing changes then. What is left to the node is what the specs cannot say (the
driver's ``driver.setpoint_timeout >= can.cycle_period``, the cueing's reconfigure check).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.parameters import ParameterSpec, check_value


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """Return the ROS descriptor of ``spec``: description with unit, read-only, range."""
    described = ParameterDescriptor(
        name=spec.name, description=spec.text, read_only=spec.read_only
    )
    if spec.choices:
        described.additional_constraints = spec.accepts()
    if spec.low is not None and spec.high is not None:
        if spec.type is int:
            described.integer_range = [
                IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)
            ]
        elif spec.type is float:
            described.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
            ]
    return described


def declare(
    node: Node, specs: Iterable[ParameterSpec], values: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Declare ``specs`` on ``node``, valued from ``values`` (default: platform.yaml).

    Returns the values the node holds then (its overrides applied). A spec without a
    value raises KeyError; a value the node refuses raises rclpy's
    InvalidParameterValueException (with the reason of its on-set callback).
    """
    shipped = load_parameters() if values is None else values
    specs = list(specs)
    for spec in specs:
        if spec.name not in shipped:
            raise KeyError(f'{spec.name} is missing from the shipped config/platform.yaml')
        node.declare_parameter(spec.name, shipped[spec.name], descriptor(spec))
    return {spec.name: node.get_parameter(spec.name).value for spec in specs}


def check(
    specs: Mapping[str, ParameterSpec], parameters: Iterable[Parameter]
) -> SetParametersResult:
    """Check a set-parameters request against ``specs`` (by name); refused with the reason.

    Parameters without a spec (``use_sim_time``) are left to rclpy.
    """
    for parameter in parameters:
        spec = specs.get(parameter.name)
        reason = None if spec is None else check_value(spec, parameter.value)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)

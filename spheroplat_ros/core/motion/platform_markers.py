"""The platform's bodies in 3D as plain data, for RViz markers and the URDF's visuals.

Everything here is in base_link (m; on the yaw axis at the turntable's top, z up) and
computed from the kinematics core, so a marker can never disagree with the published
joint states. The state node turns each :class:`MarkerSpec` into a
``visualization_msgs/Marker``; :mod:`spheroplat_ros.core.motion.urdf_model` uses the same
:class:`BodyDimensions` for the URDF's visuals.

Bodies: the turntable (a cylinder below base_link), two posts carrying the ground pivots,
the four links of the four-bar (ground link A-D, input crank A-B, coupler B-C, output
crank D-C) as cylinders between their joints, the chair (seat and backrest boxes at the
rod centre S, turned by the chair's orientation), a simple operator (torso and head
spheres), the translucent head-centre sphere of radius r around the neutral head point,
and a short trail of the head centre.

>>> from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
>>> kin = PlatformKinematics(LinkageGeometry(0.5, 0.5, 0.9, 0.5, 1.22, 'below'))
>>> specs = platform_markers(kin, BodyDimensions.from_geometry(kin.geometry), 0.0, 0.0,
...                          head_radius=0.01, trail=[])
>>> sphere = next(s for s in specs if s.namespace == 'head_sphere')
>>> [round(v, 6) for v in sphere.position], sphere.scale
([0.0, 0.0, 1.82], (0.02, 0.02, 0.02))
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics

logger = logging.getLogger(__name__)

Vector3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]  #: (x, y, z, w)
Colour = tuple[float, float, float, float]  #: (r, g, b, a), each in [0, 1]

IDENTITY: Quaternion = (0.0, 0.0, 0.0, 1.0)

#: Colours of the bodies (r, g, b, a).
COLOURS: dict[str, Colour] = {
    'turntable': (0.35, 0.35, 0.40, 1.0),
    'post': (0.55, 0.55, 0.60, 1.0),
    'ground_link': (0.45, 0.45, 0.50, 1.0),
    'input_crank': (0.85, 0.30, 0.10, 1.0),
    'coupler': (0.95, 0.75, 0.10, 1.0),
    'output_crank': (0.20, 0.45, 0.85, 1.0),
    'chair': (0.15, 0.15, 0.15, 1.0),
    'operator': (0.90, 0.75, 0.60, 1.0),
    'head_sphere_ok': (0.10, 0.80, 0.20, 0.35),
    'head_sphere_out': (0.90, 0.10, 0.10, 0.35),
    'head_centre': (0.0, 0.0, 0.0, 1.0),
    'trail': (0.60, 0.10, 0.80, 1.0),
}


class Shape(Enum):
    """Marker shapes, named as in visualization_msgs/Marker."""

    CUBE = 'cube'
    SPHERE = 'sphere'
    CYLINDER = 'cylinder'
    LINE_STRIP = 'line_strip'


@dataclass(frozen=True)
class MarkerSpec:
    """One marker in base_link.

    ``scale`` (m) follows visualization_msgs/Marker: a box's edges, a sphere's or a
    cylinder's diameters (x, y) and a cylinder's length (z, along its local z axis), a
    line strip's width (x). ``points`` (m) are a line strip's vertices.
    """

    namespace: str
    marker_id: int
    shape: Shape
    position: Vector3
    orientation: Quaternion
    scale: Vector3
    colour: Colour
    points: tuple[Vector3, ...] = ()


@dataclass(frozen=True)
class BodyDimensions:
    """Visual sizes of the bodies (m); derived from the linkage geometry.

    They only draw the platform: the kinematics never reads them. Seat and torso are
    placed along the chair's own z axis, from the rod centre S up towards the head.
    """

    turntable_radius: float
    turntable_thickness: float
    link_diameter: float
    seat_size: Vector3  #: (depth x, width y, thickness z) of the seat box
    seat_height: float  #: seat centre above S, along the chair's z
    backrest_size: Vector3
    torso_size: Vector3  #: diameters of the torso ellipsoid
    torso_height: float  #: torso centre above S, along the chair's z
    operator_head_diameter: float

    @classmethod
    def from_geometry(cls, geometry: LinkageGeometry) -> BodyDimensions:
        """Proportions that fit the linkage: a turntable just wider than the pivots.

        >>> dims = BodyDimensions.from_geometry(LinkageGeometry(0.5, 0.5, 0.9, 0.5, 1.22))
        >>> round(dims.turntable_radius, 3)
        0.675
        """
        h = geometry.head_height
        reach = max(geometry.ground_link, geometry.coupler) / 2.0
        seat_height = 0.35 * h
        return cls(
            turntable_radius=reach * 1.5,
            turntable_thickness=0.05,
            link_diameter=0.04,
            seat_size=(0.45, 0.45, 0.06),
            seat_height=seat_height,
            backrest_size=(0.06, 0.45, 0.55),
            torso_size=(0.25, 0.38, 0.55),
            torso_height=seat_height + 0.35,
            operator_head_diameter=0.2,
        )

    @property
    def backrest_offset(self) -> Vector3:
        """Backrest centre in the chair frame (m): behind the seat, rising from it."""
        return (
            -(self.seat_size[0] - self.backrest_size[0]) / 2.0,
            0.0,
            self.seat_height + self.seat_size[2] / 2.0 + self.backrest_size[2] / 2.0,
        )


def _vec(point: ArrayLike) -> Vector3:
    x, y, z = (float(v) for v in np.asarray(point, dtype=np.float64).reshape(3))
    return (x, y, z)


def _quat(rotation: Rotation) -> Quaternion:
    x, y, z, w = (float(v) for v in rotation.as_quat())
    return (x, y, z, w)


def plane_to_base(geometry: LinkageGeometry, yaw: float, point: ArrayLike) -> NDArray[np.float64]:
    """Map a linkage-plane point (x forward, y up; m) to base_link (m) at yaw (rad).

    The plane is the turntable's x-z plane lifted by ``rod_centre_height``, turned by the
    yaw about +z.

    >>> plane_to_base(LinkageGeometry(0.5, 0.5, 0.9, 0.5, 1.22), math.pi / 2, (1.0, 0.0))
    array([6.123234e-17, 1.000000e+00, 6.000000e-01])
    """
    x, y = (float(v) for v in np.asarray(point, dtype=np.float64).reshape(2))
    return np.array([math.cos(yaw) * x, math.sin(yaw) * x, y + geometry.rod_centre_height])


def linkage_points(
    kinematics: PlatformKinematics, yaw: float, crank: float
) -> dict[str, NDArray[np.float64]]:
    """Joints A, B, C, D, rod centre S and head H in base_link (m) at yaw, crank (rad)."""
    pose = kinematics.forward(crank)
    plane = {
        'A': kinematics.pivot_a,
        'B': pose.joint_b,
        'C': pose.joint_c,
        'D': kinematics.pivot_d,
        'S': pose.rod_centre,
        'H': pose.head,
    }
    return {name: plane_to_base(kinematics.geometry, yaw, p) for name, p in plane.items()}


def segment_pose(start: ArrayLike, end: ArrayLike) -> tuple[Vector3, Quaternion, float]:
    """Centre (m), orientation and length (m) of a cylinder whose local z runs start→end.

    >>> centre, q, length = segment_pose((0, 0, 0), (0, 0, 2))
    >>> centre, q, length
    ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0), 2.0)
    """
    a = np.asarray(start, dtype=np.float64)
    b = np.asarray(end, dtype=np.float64)
    axis = b - a
    length = float(np.linalg.norm(axis))
    if length <= 0.0:
        return _vec((a + b) / 2.0), IDENTITY, 0.0
    d = axis / length
    # Shortest rotation taking +z to d: axis z×d, half-angle form; antiparallel: about x.
    # Near antiparallel 1 + d_z cancels: there it is (d_x² + d_y²) / (1 - d_z), the same
    # number without the cancellation. Antiparallel only when (x, y, w) all vanish (a test
    # on w alone sent (0, 1e-6, -1) straight down, 5e-7 m off at its end).
    x, y = -float(d[1]), float(d[0])
    w = 1.0 + float(d[2]) if d[2] >= 0.0 else (x * x + y * y) / (1.0 - float(d[2]))
    norm = math.sqrt(x * x + y * y + w * w)
    if norm < 1e-12:
        return _vec((a + b) / 2.0), (1.0, 0.0, 0.0, 0.0), length
    return _vec((a + b) / 2.0), (x / norm + 0.0, y / norm + 0.0, 0.0, w / norm), length


class HeadTrail:
    """The last ``length`` head positions (m, base_link), oldest first.

    >>> trail = HeadTrail(2)
    >>> for z in (1.0, 2.0, 3.0):
    ...     trail.append((0.0, 0.0, z))
    >>> [p[2] for p in trail.points()]
    [2.0, 3.0]
    """

    def __init__(self, length: int) -> None:
        if length < 0:
            raise ValueError(f'trail length must be >= 0, got {length}')
        self._points: deque[Vector3] = deque(maxlen=length)

    @property
    def length(self) -> int:
        """Most points kept."""
        return self._points.maxlen or 0

    def resize(self, length: int) -> None:
        """Keep at most ``length`` points from now on (the newest ones survive)."""
        if length < 0:
            raise ValueError(f'trail length must be >= 0, got {length}')
        self._points = deque(self._points, maxlen=length)

    def append(self, point: ArrayLike) -> None:
        """Add a head position (m)."""
        if self._points.maxlen:
            self._points.append(_vec(point))

    def points(self) -> tuple[Vector3, ...]:
        """Return the kept points, oldest first."""
        return tuple(self._points)


def platform_markers(
    kinematics: PlatformKinematics,
    dimensions: BodyDimensions,
    yaw: float,
    crank: float,
    *,
    head_radius: float,
    trail: Iterable[Vector3],
) -> list[MarkerSpec]:
    """Every marker of the platform at turntable yaw and crank joint angle (rad).

    ``head_radius`` (m) is limits.head_radius: the sphere around the neutral head point
    that the head centre must not leave; it turns red when the head is outside.
    """
    points = linkage_points(kinematics, yaw, crank)
    chair = Rotation.from_quat(kinematics.chair_quaternion(yaw, crank))
    turntable = Rotation.from_euler('z', yaw)
    specs: list[MarkerSpec] = []

    def add(
        namespace: str,
        shape: Shape,
        position: ArrayLike,
        orientation: Quaternion,
        scale: Vector3,
        colour: str,
        points_: tuple[Vector3, ...] = (),
    ) -> None:
        marker_id = sum(1 for s in specs if s.namespace == namespace)
        specs.append(
            MarkerSpec(
                namespace,
                marker_id,
                shape,
                _vec(position),
                orientation,
                scale,
                COLOURS[colour],
                points_,
            )
        )

    def add_segment(namespace: str, start: ArrayLike, end: ArrayLike, colour: str) -> None:
        centre, q, length = segment_pose(start, end)
        d = dimensions.link_diameter
        add(namespace, Shape.CYLINDER, centre, q, (d, d, length), colour)

    t = dimensions.turntable_thickness
    r = dimensions.turntable_radius
    add(
        'turntable',
        Shape.CYLINDER,
        (0.0, 0.0, -t / 2.0),
        _quat(turntable),
        (2 * r, 2 * r, t),
        'turntable',
    )
    for pivot in ('A', 'D'):
        foot = points[pivot] * np.array([1.0, 1.0, 0.0])
        add_segment('posts', foot, points[pivot], 'post')
    add_segment('ground_link', points['A'], points['D'], 'ground_link')
    add_segment('input_crank', points['A'], points['B'], 'input_crank')
    add_segment('coupler', points['B'], points['C'], 'coupler')
    add_segment('output_crank', points['D'], points['C'], 'output_crank')

    def in_chair(offset: Vector3) -> NDArray[np.float64]:
        return points['S'] + chair.apply(np.asarray(offset, dtype=np.float64))

    q_chair = _quat(chair)
    add(
        'chair',
        Shape.CUBE,
        in_chair((0.0, 0.0, dimensions.seat_height)),
        q_chair,
        dimensions.seat_size,
        'chair',
    )
    add(
        'chair',
        Shape.CUBE,
        in_chair(dimensions.backrest_offset),
        q_chair,
        dimensions.backrest_size,
        'chair',
    )
    add(
        'operator',
        Shape.SPHERE,
        in_chair((0.0, 0.0, dimensions.torso_height)),
        q_chair,
        dimensions.torso_size,
        'operator',
    )
    head_d = dimensions.operator_head_diameter
    add('operator', Shape.SPHERE, points['H'], q_chair, (head_d, head_d, head_d), 'operator')
    add('head_centre', Shape.SPHERE, points['H'], IDENTITY, (0.02, 0.02, 0.02), 'head_centre')

    deviation = float(kinematics.head_deviation(crank))
    inside = deviation <= head_radius
    diameter = 2.0 * head_radius
    add(
        'head_sphere',
        Shape.SPHERE,
        kinematics.neutral_head_position(),
        IDENTITY,
        (diameter, diameter, diameter),
        'head_sphere_ok' if inside else 'head_sphere_out',
    )
    trail_points = tuple(trail)
    if len(trail_points) >= 2:
        add(
            'head_trail',
            Shape.LINE_STRIP,
            (0.0, 0.0, 0.0),
            IDENTITY,
            (0.005, 0.0, 0.0),
            'trail',
            trail_points,
        )
    return specs

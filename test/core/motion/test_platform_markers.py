"""Marker geometry: every body where the kinematics core says, for any pose."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.motion.platform_markers import (
    COLOURS,
    BodyDimensions,
    HeadTrail,
    Shape,
    linkage_points,
    platform_markers,
    segment_pose,
)

PARAMS = load_parameters()
KIN = PlatformKinematics(LinkageGeometry.from_parameters(PARAMS))
DIMS = BodyDimensions.from_geometry(KIN.geometry)
CRANK_LO, CRANK_HI = KIN.crank_limits(PARAMS['limits.tilt'])
R = PARAMS['limits.head_radius']

coordinates = st.floats(-5, 5)
points = st.tuples(coordinates, coordinates, coordinates)
poses = st.tuples(st.floats(-math.pi, math.pi), st.floats(CRANK_LO, CRANK_HI))


def cylinder_ends(spec):
    axis = Rotation.from_quat(spec.orientation).apply([0.0, 0.0, 1.0])
    centre = np.array(spec.position)
    half = spec.scale[2] / 2
    return centre - half * axis, centre + half * axis


@settings(max_examples=200, deadline=None)
@given(start=points, end=points)
def test_segment_pose_puts_the_cylinder_between_its_ends(start, end):
    centre, quaternion, length = segment_pose(start, end)
    assert np.linalg.norm(quaternion) == pytest.approx(1.0)
    assert length == pytest.approx(np.linalg.norm(np.subtract(end, start)), abs=1e-12)
    axis = Rotation.from_quat(quaternion).apply([0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.array(centre) - length / 2 * axis, start, atol=1e-9)
    np.testing.assert_allclose(np.array(centre) + length / 2 * axis, end, atol=1e-9)


@pytest.mark.parametrize(
    ('start', 'end'), [((0, 0, 1), (0, 1e-6, 0)), ((0, 0, 0), (0, 1.192092896e-07, -1.0))]
)
def test_segment_pose_nearly_straight_down_keeps_its_direction(start, end):
    # Found by hypothesis (the second in a fresh-clone run): a segment a hair off
    # antiparallel was drawn straight down, or tilted by a cancelled 1 + d_z.
    centre, quaternion, length = segment_pose(start, end)
    axis = Rotation.from_quat(quaternion).apply([0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.array(centre) - length / 2 * axis, start, atol=1e-12)
    np.testing.assert_allclose(np.array(centre) + length / 2 * axis, end, atol=1e-12)


def test_segment_pose_straight_down():
    _, quaternion, _ = segment_pose((0, 0, 1), (0, 0, 0))
    np.testing.assert_allclose(Rotation.from_quat(quaternion).apply([0, 0, 1]), [0, 0, -1])


@settings(max_examples=50, deadline=None)
@given(pose=poses)
def test_linkage_points_are_the_kinematics_points_in_3d(pose):
    yaw, crank = pose
    p = linkage_points(KIN, yaw, crank)
    g = KIN.geometry
    # Head: the kinematics core's own 3D map, an independent path.
    np.testing.assert_allclose(p['H'], KIN.head_position(yaw, crank), atol=1e-12)
    # Rigid links keep their lengths; the loop closes.
    for a, b, length in (
        ('A', 'B', g.input_crank),
        ('B', 'C', g.coupler),
        ('D', 'C', g.output_crank),
        ('A', 'D', g.ground_link),
    ):
        assert np.linalg.norm(p[a] - p[b]) == pytest.approx(length, abs=1e-9)
    # Everything lies in the linkage plane, the turntable's x-z plane turned by the yaw.
    normal = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    for name, point in p.items():
        assert abs(float(np.dot(point, normal))) < 1e-9, name
    np.testing.assert_allclose(p['S'], (p['B'] + p['C']) / 2, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(pose=poses)
def test_link_markers_join_the_joints(pose):
    yaw, crank = pose
    p = linkage_points(KIN, yaw, crank)
    specs = {
        (s.namespace, s.marker_id): s
        for s in platform_markers(KIN, DIMS, yaw, crank, head_radius=R, trail=[])
    }
    for namespace, a, b in (
        ('input_crank', 'A', 'B'),
        ('coupler', 'B', 'C'),
        ('output_crank', 'D', 'C'),
        ('ground_link', 'A', 'D'),
    ):
        spec = specs[(namespace, 0)]
        assert spec.shape is Shape.CYLINDER
        start, end = cylinder_ends(spec)
        np.testing.assert_allclose(start, p[a], atol=1e-9)
        np.testing.assert_allclose(end, p[b], atol=1e-9)
    chair_q = KIN.chair_quaternion(yaw, crank)
    for key in (('chair', 0), ('chair', 1), ('operator', 0), ('operator', 1)):
        # Same rotation (q or -q).
        assert abs(abs(float(np.dot(specs[key].orientation, chair_q))) - 1.0) < 1e-9
    np.testing.assert_allclose(specs[('operator', 1)].position, p['H'], atol=1e-12)
    np.testing.assert_allclose(specs[('head_centre', 0)].position, p['H'], atol=1e-12)
    # The seat sits on the chair's own z axis above the rod centre.
    seat_up = Rotation.from_quat(chair_q).apply([0, 0, DIMS.seat_height])
    np.testing.assert_allclose(specs[('chair', 0)].position, p['S'] + seat_up, atol=1e-9)
    turntable = specs[('turntable', 0)]
    assert turntable.position[2] < 0.0 and turntable.scale[0] == 2 * DIMS.turntable_radius
    for spec in specs.values():
        assert all(math.isfinite(v) for v in (*spec.position, *spec.orientation, *spec.scale))
        assert all(0.0 <= c <= 1.0 for c in spec.colour)


def test_head_sphere_around_the_neutral_head_and_red_outside():
    neutral = platform_markers(KIN, DIMS, 0.3, 0.0, head_radius=R, trail=[])
    sphere = next(s for s in neutral if s.namespace == 'head_sphere')
    np.testing.assert_allclose(sphere.position, KIN.neutral_head_position(), atol=1e-12)
    assert sphere.scale == (2 * R, 2 * R, 2 * R)
    assert sphere.colour == COLOURS['head_sphere_ok'] and sphere.colour[3] < 1.0
    deviation = float(KIN.head_deviation(CRANK_HI))
    assert deviation > 1e-4
    far = platform_markers(KIN, DIMS, 0.3, CRANK_HI, head_radius=deviation / 2, trail=[])
    assert (
        next(s for s in far if s.namespace == 'head_sphere').colour == COLOURS['head_sphere_out']
    )
    near = platform_markers(KIN, DIMS, 0.3, CRANK_HI, head_radius=deviation * 2, trail=[])
    assert (
        next(s for s in near if s.namespace == 'head_sphere').colour == COLOURS['head_sphere_ok']
    )


def test_trail_is_bounded_and_drawn_as_a_line_strip():
    trail = HeadTrail(5)
    for k in range(12):
        trail.append((0.0, 0.0, float(k)))
    assert [p[2] for p in trail.points()] == [7.0, 8.0, 9.0, 10.0, 11.0]
    specs = platform_markers(KIN, DIMS, 0.0, 0.0, head_radius=R, trail=trail.points())
    line = next(s for s in specs if s.namespace == 'head_trail')
    assert line.shape is Shape.LINE_STRIP and line.points == trail.points()
    trail.resize(2)
    assert [p[2] for p in trail.points()] == [10.0, 11.0]
    trail.resize(0)
    trail.append((1.0, 1.0, 1.0))
    assert trail.points() == ()
    assert not any(
        s.namespace == 'head_trail'
        for s in platform_markers(KIN, DIMS, 0.0, 0.0, head_radius=R, trail=())
    )
    with pytest.raises(ValueError):
        HeadTrail(-1)


def test_marker_ids_are_unique_per_namespace():
    specs = platform_markers(KIN, DIMS, 0.0, 0.0, head_radius=R, trail=[(0, 0, 0), (0, 0, 1)])
    keys = [(s.namespace, s.marker_id) for s in specs]
    assert len(keys) == len(set(keys))
    assert {
        'turntable',
        'posts',
        'ground_link',
        'input_crank',
        'coupler',
        'output_crank',
        'chair',
        'operator',
        'head_sphere',
        'head_trail',
    } <= {k[0] for k in keys}

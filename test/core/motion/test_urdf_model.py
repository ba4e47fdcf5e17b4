"""The URDF: generated from the parameters, shipped unchanged, and it agrees with the
kinematics core for the joint values the state node publishes."""

import io
import math

import numpy as np
import pytest
import yourdfpy

from spheroplat_ros.cli.main import main
from spheroplat_ros.core.can.pdo import encode_tpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import JOINT_NAMES, LinkageGeometry, PlatformKinematics
from spheroplat_ros.core.motion.urdf_model import LINKS, build_urdf
from spheroplat_ros.core.state.platform_state import PlatformStateTracker

from conftest import PLATFORM_YAML, REPO_ROOT

SHIPPED_URDF = REPO_ROOT / 'urdf' / 'spheroplat.urdf'
PARAMS = load_parameters(PLATFORM_YAML)
TOL = 1e-6  # m, and rad for orientations


def test_shipped_urdf_is_what_the_generator_makes_from_the_shipped_config():
    assert SHIPPED_URDF.read_text() == build_urdf(PARAMS), (
        'urdf/spheroplat.urdf is stale: run spheroplat urdf -o urdf/spheroplat.urdf'
    )


def test_spheroplat_urdf_writes_the_same_text(tmp_path, capsys):
    out = tmp_path / 'x.urdf'
    assert main(['urdf', '--params-file', str(PLATFORM_YAML), '-o', str(out)]) == 0
    assert out.read_text() == build_urdf(PARAMS)
    assert main(['urdf']) == 0  # the shipped parameters, to stdout
    assert capsys.readouterr().out == SHIPPED_URDF.read_text()


def test_spheroplat_urdf_says_why_it_cannot_read_the_parameters(tmp_path, capsys):
    assert main(['urdf', '--params-file', str(tmp_path / 'missing.yaml')]) == 2
    assert 'missing.yaml' in capsys.readouterr().err


def _published_joints(params, yaw: float, crank: float) -> dict[str, float]:
    """What the state node puts on joint_states for drives at these angles."""
    tracker = PlatformStateTracker.from_parameters(params)
    for joint, angle in (('yaw', yaw), ('crank', crank)):
        scaling = JointScaling.from_parameters(params, joint)
        node_id = int(params[f'drives.{joint}.node_id'])
        tracker.feed(0x180 + node_id, encode_tpdo1(0x1627, scaling.to_counts(angle)), 0.0)
    state = tracker.platform_state()
    return dict(zip(state.joint_names, state.positions, strict=True))


def _poses(params):
    kin = PlatformKinematics(LinkageGeometry.from_parameters(params))
    lo, hi = kin.crank_limits(params['limits.tilt'])
    cranks = [lo, 0.5 * lo, 0.0, 0.3 * hi, hi]
    yaws = [0.0, 1.0, -2.5, math.pi * 0.999]
    return kin, [(y, c) for y in yaws for c in cranks]


GEOMETRIES = {
    'shipped': PARAMS,
    # Another assembly and unequal cranks: the generator is not right by symmetry.
    'above, unequal cranks': {
        **PARAMS,
        'geometry.assembly': 'above',
        'geometry.output_crank': 0.55,
        'geometry.coupler': 0.8,
        'geometry.rod_centre_height': 1.5,
    },
}


@pytest.mark.parametrize('name', list(GEOMETRIES))
def test_urdf_tree_closes_the_loop_and_puts_the_head_where_the_kinematics_says(name):
    params = GEOMETRIES[name]
    robot = yourdfpy.URDF.load(io.BytesIO(build_urdf(params).encode()))
    assert set(JOINT_NAMES) <= set(robot.joint_map)
    assert robot.base_link == LINKS['base']
    assert set(robot.actuated_joint_names) == set(JOINT_NAMES)
    kin, poses = _poses(params)
    g = kin.geometry
    for yaw, crank in poses:
        joints = _published_joints(params, yaw, crank)
        robot.update_cfg(joints)
        yaw_pub, crank_pub = joints['yaw'], joints['crank']
        head = robot.get_transform(LINKS['head'], LINKS['base'])
        np.testing.assert_allclose(
            head[:3, 3],
            kin.head_position(yaw_pub, crank_pub),
            atol=TOL,
            err_msg=f'{name} yaw={yaw} crank={crank}',
        )
        # The loop closes: the coupler's C end is the output crank's tip.
        c_from_coupler = robot.get_transform(LINKS['coupler'], LINKS['base']) @ np.array(
            [g.coupler, 0.0, 0.0, 1.0]
        )
        c_from_output = robot.get_transform(LINKS['output_crank'], LINKS['base']) @ np.array(
            [g.output_crank, 0.0, 0.0, 1.0]
        )
        np.testing.assert_allclose(c_from_coupler, c_from_output, atol=TOL)
        # And the chair is turned as chair_quaternion says.
        chair = robot.get_transform(LINKS['chair'], LINKS['base'])
        x, y, z, w = kin.chair_quaternion(yaw_pub, crank_pub)
        expected = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(chair[:3, :3], expected, atol=TOL)


def test_joint_types_and_limits_follow_the_parameters():
    robot = yourdfpy.URDF.load(io.BytesIO(build_urdf(PARAMS).encode()))
    kin, _ = _poses(PARAMS)
    crank = robot.joint_map['crank']
    lo, hi = kin.crank_limits(PARAMS['limits.tilt'])
    assert crank.type == 'revolute'
    assert crank.limit.lower == pytest.approx(lo) and crank.limit.upper == pytest.approx(hi)
    assert crank.limit.velocity == pytest.approx(PARAMS['limits.crank_velocity'])
    yaw = robot.joint_map['yaw']
    if PARAMS['limits.yaw_continuous']:
        assert yaw.type == 'continuous'
    else:
        assert yaw.type == 'revolute'
        assert yaw.limit.lower == pytest.approx(PARAMS['limits.yaw_min'])
        assert yaw.limit.upper == pytest.approx(PARAMS['limits.yaw_max'])
    continuous = build_urdf({**PARAMS, 'limits.yaw_continuous': True})
    yaw_joint = yourdfpy.URDF.load(io.BytesIO(continuous.encode())).joint_map['yaw']
    assert yaw_joint.type == 'continuous'
    for name in ('coupler', 'output_crank'):
        assert robot.joint_map[name].type == 'continuous'

"""Input conventions: each preset turns its source's physical motion into REP 103/145."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spheroplat_ros.core.cueing.input_conventions import (
    PRESETS,
    ConventionError,
    OdometryToSpecificForce,
    convention,
)
from spheroplat_ros.core.physics import STANDARD_GRAVITY

from conftest import REPO_ROOT

G = STANDARD_GRAVITY

# A physical situation in FLU: braking at 3 m/s², turning left at 0.2 rad/s with a lateral
# force to the left of 2 m/s², rolling right-side-down at 0.05 rad/s, pitching down 0.01.
F_FLU = (-3.0, 2.0, G)
W_FLU = (0.05, 0.01, 0.2)


def _as_source(name):
    """What each source would send for F_FLU / W_FLU, written from its own documentation."""
    fx, fy, fz = F_FLU
    wx, wy, wz = W_FLU
    return {
        'rep103': ((fx, fy, fz), (wx, wy, wz)),
        'gazebo': ((fx, fy, fz), (wx, wy, wz)),
        # left-handed CARLA axes (x forward, y right, z up): y flips, and the left-hand
        # rule flips the rotations about x and z (ros-bridge PR #267)
        'carla': ((fx, -fy, fz), (-wx, wy, -wz)),
        # NED body axes: forward, right, down
        'airsim': ((fx, -fy, -fz), (wx, -wy, -wz)),
        'comma2k19': ((fx, -fy, -fz), (wx, -wy, -wz)),
        'telexistence': ((fx, fy, fz), (wx, wy, wz)),
        # minus the specific force on FLU axes, gyro in deg/s
        'balzer82': ((-fx, -fy, -fz), tuple(math.degrees(v) for v in (wx, wy, wz))),
    }[name]


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_each_preset_recovers_the_physical_motion(name):
    linear, angular = _as_source(name)
    f, w = convention(name).to_flu(linear, angular)
    np.testing.assert_allclose(f, F_FLU, atol=1e-12)
    if name == 'telexistence':
        assert w is None  # the head's rotations are the operator's own
    else:
        np.testing.assert_allclose(w, W_FLU, atol=1e-12)


AT_REST = {  # what each source's accelerometer reads standing still
    'rep103': (0, 0, G),
    'gazebo': (0, 0, G),
    'carla': (0, 0, G),
    'telexistence': (0, 0, G),
    'airsim': (0, 0, -G),
    'comma2k19': (0, 0, -G),
    'balzer82': (0, 0, -G),
}


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_at_rest_every_preset_reads_plus_g_up(name):
    f, _ = convention(name).to_flu(AT_REST[name], None)
    assert f == pytest.approx((0.0, 0.0, G))


def test_kinematic_acceleration_gets_gravity_added():
    f, w = convention('rep103').to_flu((1.0, 0.0, 0.0), None, gravity_included=False)
    assert f == pytest.approx((1.0, 0.0, G)) and w is None


@given(st.tuples(*[st.floats(-40, 40)] * 3), st.tuples(*[st.floats(-10, 10)] * 3))
def test_frd_conversion_is_a_proper_rotation(linear, angular):
    # a rotation keeps norms and the cross product (the rigid-body relation a = ω × v)
    f, w = convention('airsim').to_flu(linear, angular)
    assert np.linalg.norm(f) == pytest.approx(np.linalg.norm(linear))
    np.testing.assert_allclose(
        np.cross(w, f),
        np.array(convention('airsim').to_flu(tuple(np.cross(angular, linear)), None)[0]),
        atol=1e-9,
    )


def test_docs_table_names_every_preset():
    text = (REPO_ROOT / 'docs' / 'cueing.md').read_text()
    for name in PRESETS:
        assert f'| `{name}` |' in text, name


def test_unknown_convention_lists_the_known_ones():
    with pytest.raises(ConventionError, match='rep103'):
        convention('unity')


# ---------------------------------------------------------------------------- odometry
_bad_value = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e200, 1e6])


@given(
    at=st.integers(1, 60),
    field=st.sampled_from(['time', 'vx', 'vy', 'wz']),
    value=_bad_value,
)
def test_one_bad_odometry_sample_costs_only_itself(at, field, value):
    # Braking at 3 m/s² in a straight line, 100 Hz; one sample of it replaced by a bad one.
    odo = OdometryToSpecificForce()
    out = []
    for k in range(200):
        t, v, w = 0.01 * k, [20.0 - 0.03 * k, 0.0, 0.0], [0.0, 0.0, 0.0]
        if k == at:
            if field == 'time':
                t = value if not math.isfinite(value) else math.copysign(1e9, value)
            elif field == 'wz':
                w[2] = value
            else:
                v['xy'.index(field[1])] = value
        out.append(odo.update(t, tuple(v), tuple(w)))
    # After the bad one the derivative is back within ten time constants (0.05 s).
    for f in out[at + 50 :]:
        assert f is not None
        assert f[0] == pytest.approx(-3.0, abs=1e-3)
        assert f[1] == pytest.approx(0.0, abs=1e-9) and f[2] == pytest.approx(G)

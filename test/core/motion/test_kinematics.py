"""Kinematics core: every claim of spheroplat_ros.core.motion.kinematics against ground truth.

Ground truths used here, none of them the code under test: the loop's own link lengths,
a published four-bar case (Norton), Norton's closed-form position equations written out
independently, brute-force sampling of the loop-closure condition, finite differences and
the implicit-function theorem on the loop equations, and scipy's rotations.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import (
    AssemblyError,
    LinkageError,
    LinkageGeometry,
    PlatformKinematics,
    UnreachableError,
    solve_fourbar,
    wrap_angle,
)

ALPHA = math.radians(20.0)

#: Named geometries (l0, l1, l2, l3, assembly) covering each class of four-bar that has
#: a neutral pose with the coupler horizontal; found by sampling and classified by hand.
GEOMETRIES = {
    # non-Grashof (s + l > p + q): triple rockers, the crank toggles at both ends
    'compact_above': (0.9, 0.5, 0.5, 0.5, 'above'),
    'seed_like_below': (0.5, 0.5, 0.9, 0.5, 'below'),
    'unequal_above': (1.5, 1.01, 0.43, 0.71, 'above'),
    'long_reach_below': (0.19, 1.05, 1.32, 0.42, 'below'),  # range reaches past ±π
    # Grashof, coupler shortest: double rocker
    'double_rocker_above': (0.8, 0.71, 0.38, 0.55, 'above'),
    'double_rocker_below': (1.36, 1.28, 0.65, 0.79, 'below'),
    # Grashof, ground shortest: drag link, both cranks and the coupler turn fully
    'drag_link_above': (0.2, 1.3, 1.26, 0.3, 'above'),
    'drag_link_below': (0.22, 1.28, 0.62, 1.43, 'below'),
}


def make(name: str, head_height: float = 1.22) -> PlatformKinematics:
    l0, l1, l2, l3, assembly = GEOMETRIES[name]
    return PlatformKinematics(LinkageGeometry(l0, l1, l2, l3, head_height, assembly=assembly))


def shipped() -> PlatformKinematics:
    return PlatformKinematics(LinkageGeometry.from_parameters(load_parameters()))


def loop_residual(kin: PlatformKinematics, pose) -> float:
    """Worst violation (m) of |B-A| = l1, |C-B| = l2, |C-D| = l3."""
    g = kin.geometry
    errors = [
        np.hypot(*np.moveaxis(pose.joint_b - kin.pivot_a, -1, 0)) - g.input_crank,
        np.hypot(*np.moveaxis(pose.joint_c - pose.joint_b, -1, 0)) - g.coupler,
        np.hypot(*np.moveaxis(pose.joint_c - kin.pivot_d, -1, 0)) - g.output_crank,
    ]
    return float(max(np.max(np.abs(e)) for e in errors))


def working_cranks(kin: PlatformKinematics, n: int = 2001, inset: float = 2e-9) -> np.ndarray:
    """Cranks (rad) over the whole reachable range, dense, up to `inset` from the toggles."""
    lo, hi = kin.reachable_crank
    if (lo, hi) == (-math.pi, math.pi):
        return np.linspace(-2.0 * math.pi, 2.0 * math.pi, n)
    near_ends = np.logspace(-8.5, -2.0, 40)
    return np.concatenate([np.linspace(lo + inset, hi - inset, n), lo + near_ends, hi - near_ends])


def closes(kin: PlatformKinematics, crank: np.ndarray) -> np.ndarray:
    """Brute-force loop-closure test: |D - B| within [|l2 - l3|, l2 + l3]."""
    g = kin.geometry
    phi1 = kin.phi1_neutral + crank
    b = kin.pivot_a + g.input_crank * np.stack([np.cos(phi1), np.sin(phi1)], axis=-1)
    diagonal = np.hypot(*(kin.pivot_d - b).T)
    return (diagonal >= abs(g.coupler - g.output_crank)) & (diagonal <= g.coupler + g.output_crank)


def brute_force_interval(kin: PlatformKinematics, n: int = 400_001):
    """The closing interval around neutral found by sampling two turns; None: a full turn."""
    crank = np.linspace(-2.0 * math.pi, 2.0 * math.pi, n)
    ok = closes(kin, crank)
    centre = n // 2
    assert ok[centre]
    open_left = np.flatnonzero(~ok[:centre])
    open_right = np.flatnonzero(~ok[centre:])
    if open_left.size == 0 and open_right.size == 0:
        return None
    lo = crank[open_left[-1] + 1]
    hi = crank[centre + open_right[0] - 1]
    return float(lo), float(hi), float(crank[1] - crank[0])


geometry_names = pytest.mark.parametrize('name', sorted(GEOMETRIES))


# --------------------------------------------------------------------------- Norton's case
NORTON = {'a': 35.0, 'b': 25.0, 'c': 15.0, 'd': 10.0}


def norton_closed_form(theta2: float, sign: float) -> tuple[float, float]:
    """Norton, Design of Machinery, eqs. 4.10 and 4.13: (θ3, θ4); sign -1 open, +1 crossed."""
    a, b, c, d = NORTON['a'], NORTON['b'], NORTON['c'], NORTON['d']
    k1, k2, k4 = d / a, d / c, d / b
    k3 = (a * a - b * b + c * c + d * d) / (2 * a * c)
    k5 = (c * c - d * d - a * a - b * b) / (2 * a * b)
    cos2, sin2 = math.cos(theta2), math.sin(theta2)
    big_a = cos2 - k1 - k2 * cos2 + k3
    big_b = -2.0 * sin2
    big_c = k1 - (k2 + 1.0) * cos2 + k3
    big_d = cos2 - k1 + k4 * cos2 + k5
    big_f = k1 + (k4 - 1.0) * cos2 + k5
    theta4 = 2.0 * math.atan2(-big_b + sign * math.sqrt(big_b**2 - 4 * big_a * big_c), 2 * big_a)
    theta3 = 2.0 * math.atan2(-big_b + sign * math.sqrt(big_b**2 - 4 * big_d * big_f), 2 * big_d)
    return theta3 % (2 * math.pi), theta4 % (2 * math.pi)


@pytest.mark.parametrize(
    ('branch', 'theta3_deg', 'theta4_deg'),
    [
        (+1, 254.1745, 334.0983),  # open
        (-1, 187.3223, 107.3985),  # crossed
    ],
)
def test_norton_published_case(branch, theta3_deg, theta4_deg):
    phi2, phi3 = solve_fourbar(
        (0.0, 0.0),
        (NORTON['d'], 0.0),
        NORTON['a'],
        NORTON['b'],
        NORTON['c'],
        math.radians(30.0),
        branch,
    )
    assert math.degrees(float(phi2)) % 360.0 == pytest.approx(theta3_deg, abs=1e-4)
    assert math.degrees(float(phi3)) % 360.0 == pytest.approx(theta4_deg, abs=1e-4)


def test_norton_closed_form_agrees_over_the_crank_range():
    theta2 = np.radians(np.linspace(-60.0, 60.0, 49))  # where this linkage closes
    for branch, sign in ((+1, -1.0), (-1, +1.0)):
        phi2, phi3 = solve_fourbar(
            (0.0, 0.0), (NORTON['d'], 0.0), NORTON['a'], NORTON['b'], NORTON['c'], theta2, branch
        )
        for t2, p2, p3 in zip(theta2, phi2, phi3, strict=True):
            t3, t4 = norton_closed_form(float(t2), sign)
            assert abs(float(wrap_angle(p2 - t3))) < 1e-10
            assert abs(float(wrap_angle(p3 - t4))) < 1e-10


def test_solve_fourbar_raises_where_norton_does_not_close():
    # a = 35 > b + c + d - ... : at θ2 = 180° the diagonal is a + d = 45 > b + c = 40
    with pytest.raises(UnreachableError, match='does not close'):
        solve_fourbar((0.0, 0.0), (10.0, 0.0), 35.0, 25.0, 15.0, math.pi, +1)


# --------------------------------------------------------------------------- position
@geometry_names
def test_loop_closes_over_the_whole_reachable_range(name):
    kin = make(name)
    pose = kin.forward(working_cranks(kin))
    assert loop_residual(kin, pose) < 1e-9
    assert np.all(np.isfinite(pose.head)) and np.all(np.isfinite(pose.tilt))


@geometry_names
def test_neutral_pose_is_upright_with_the_rod_centre_at_the_origin(name):
    kin = make(name)
    pose = kin.forward(0.0)
    h = kin.geometry.head_height
    np.testing.assert_allclose(pose.rod_centre, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.head, [0.0, h], atol=1e-12)
    assert abs(float(pose.tilt)) < 1e-12
    np.testing.assert_allclose(
        kin.neutral_head_position(), [0.0, 0.0, kin.geometry.rod_centre_height + h]
    )
    above = GEOMETRIES[name][4] == 'above'
    assert (kin.pivot_a[1] < 0.0) == above and (kin.pivot_d[1] < 0.0) == above
    assert kin.pivot_a[0] < kin.pivot_d[0]  # A is the rear pivot


@geometry_names
def test_reachable_interval_matches_brute_force_sampling(name):
    kin = make(name)
    brute = brute_force_interval(kin)
    lo, hi = kin.reachable_crank
    if brute is None:
        assert (lo, hi) == (-math.pi, math.pi)
        kin.forward(np.array([-7.0, 3.5, 7.0]))  # a full-turn crank accepts any angle
        return
    blo, bhi, step = brute
    assert blo - step <= lo <= blo + 1e-12
    assert bhi - 1e-12 <= hi <= bhi + step
    for outside in (lo - 1e-6, hi + 1e-6):
        with pytest.raises(UnreachableError, match='outside the reachable range'):
            kin.forward(outside)


@geometry_names
def test_inverse_of_forward_is_identity_on_the_invertible_interval(name):
    kin = make(name)
    lo, hi = kin.invertible_crank
    crank = np.linspace(lo + 1e-6, hi - 1e-6, 1001)
    np.testing.assert_allclose(kin.crank_from_tilt(kin.tilt(crank)), crank, atol=1e-8)
    tilt_lo, tilt_hi = kin.reachable_tilt
    tilt = np.linspace(tilt_lo, tilt_hi, 1001)
    # (compared on the circle: a drag link's chair turns over, and θ = ±π are one pose)
    np.testing.assert_allclose(
        wrap_angle(kin.tilt(kin.crank_from_tilt(tilt)) - tilt), 0.0, atol=1e-10
    )


@geometry_names
def test_invertible_interval_ends_where_the_tilt_turns_back_or_at_a_toggle(name):
    kin = make(name)
    lo, hi = kin.invertible_crank
    crank = np.linspace(lo, hi, 4001)
    steps = np.diff(np.unwrap(kin.tilt(crank)))
    assert np.all(steps > 0) or np.all(steps < 0)  # monotonic inside
    gain_end = kin.tilt_derivatives(np.array([lo, hi]))[0]
    rlo, rhi = kin.reachable_crank
    for end, gain, toggle in ((lo, gain_end[0], rlo), (hi, gain_end[1], rhi)):
        at_toggle = abs(end - toggle) < 1e-8
        full_circle = (lo, hi) == (-math.pi, math.pi)
        assert at_toggle or full_circle or abs(gain) < 1e-6, (end, gain)


def test_inverse_refuses_tilts_past_the_monotonic_piece():
    kin = make('compact_above')
    lo, hi = kin.reachable_tilt
    for tilt in (lo - 1e-6, hi + 1e-6, 3.0):
        with pytest.raises(UnreachableError, match='outside the reachable tilt range'):
            kin.crank_from_tilt(tilt)
    with pytest.raises(UnreachableError):
        kin.crank_from_tilt(np.array([0.0, 0.1, hi + 0.01]))


def test_inverse_reaches_past_pi_where_the_interval_does():
    kin = make('long_reach_below')
    lo, _ = kin.invertible_crank
    assert lo < -math.pi + 0.3  # the interval goes close to or past -π
    crank = lo + 1e-3
    assert float(kin.crank_from_tilt(kin.tilt(crank))) == pytest.approx(crank, abs=1e-8)


def test_crank_limits_bound_the_tilt_limit():
    kin = make('compact_above')
    lo, hi = kin.crank_limits(ALPHA)
    np.testing.assert_allclose(sorted(np.abs(kin.tilt(np.array([lo, hi])))), [ALPHA, ALPHA])
    inside = np.linspace(lo, hi, 501)
    assert np.max(np.abs(kin.tilt(inside))) <= ALPHA + 1e-12


def test_array_shapes_are_kept():
    kin = make('compact_above')
    crank = np.linspace(-0.2, 0.2, 12).reshape(3, 4)
    pose = kin.forward(crank)
    assert pose.tilt.shape == (3, 4) and pose.head.shape == (3, 4, 2)
    assert kin.head_position(np.zeros((3, 4)), crank).shape == (3, 4, 3)
    assert kin.chair_quaternion(0.3, crank).shape == (3, 4, 4)
    assert kin.crank_from_tilt(pose.tilt).shape == (3, 4)
    assert np.ndim(kin.tilt(0.1)) == 0


# --------------------------------------------------------------------------- symmetry
@pytest.mark.parametrize('name', ['compact_above', 'seed_like_below', 'double_rocker_above'])
def test_equal_cranks_give_trajectories_symmetric_about_the_vertical_axis(name):
    l0, l1, l2, _, assembly = GEOMETRIES[name]
    kin = PlatformKinematics(LinkageGeometry(l0, l1, l2, l1, 1.22, assembly=assembly))
    tilt = np.linspace(0.0, 0.9 * min(-kin.reachable_tilt[0], kin.reachable_tilt[1]), 201)
    plus, minus = kin.forward(kin.crank_from_tilt(tilt)), kin.forward(kin.crank_from_tilt(-tilt))
    for point in ('rod_centre', 'head'):
        p, m = getattr(plus, point), getattr(minus, point)
        np.testing.assert_allclose(m[:, 0], -p[:, 0], atol=1e-12)
        np.testing.assert_allclose(m[:, 1], p[:, 1], atol=1e-12)
    # The mirror swaps the cranks: the input crank at -θ turns as far back as the output
    # crank turned at +θ. So equal and opposite *tilts* mirror, not equal and opposite cranks.
    neutral = kin.forward(0.0)
    np.testing.assert_allclose(minus.crank, -(plus.phi3 - neutral.phi3), atol=1e-12)


def test_equal_and_opposite_cranks_do_not_mirror_exactly():
    kin = PlatformKinematics(LinkageGeometry(0.9, 0.5, 0.5, 0.5, 1.22))
    plus, minus = kin.forward(0.3), kin.forward(-0.3)
    assert abs(float(plus.tilt + minus.tilt)) > 1e-3  # a second-order difference, not zero
    small = kin.tilt(np.array([1e-4, -1e-4]))
    assert abs(float(small[0] + small[1])) < 1e-7  # but it agrees to first order


def test_unequal_cranks_break_the_symmetry():
    kin = make('unequal_above')
    tilt = 0.1
    plus, minus = kin.forward(kin.crank_from_tilt(tilt)), kin.forward(kin.crank_from_tilt(-tilt))
    assert abs(float(plus.head[0] + minus.head[0])) > 1e-4


# --------------------------------------------------------------------------- derivatives
def loop_function(kin: PlatformKinematics, phi: np.ndarray) -> np.ndarray:
    """The vector loop l1·e(φ1) + l2·e(φ2) - l3·e(φ3) - (D - A), which is zero when closed."""
    g = kin.geometry
    p1, p2, p3 = phi
    return (
        g.input_crank * np.array([math.cos(p1), math.sin(p1)])
        + g.coupler * np.array([math.cos(p2), math.sin(p2)])
        - g.output_crank * np.array([math.cos(p3), math.sin(p3)])
        - (kin.pivot_d - kin.pivot_a)
    )


def implicit_rate(kin: PlatformKinematics, crank: float, step: float = 1e-7) -> float:
    """dφ2/dφ1 from the implicit-function theorem, with a finite-difference Jacobian."""
    pose = kin.forward(crank)
    phi = np.array([float(pose.phi1), float(pose.phi2), float(pose.phi3)])
    jac = np.empty((2, 3))
    for k in range(3):
        dphi = np.zeros(3)
        dphi[k] = step
        jac[:, k] = (loop_function(kin, phi + dphi) - loop_function(kin, phi - dphi)) / (2 * step)
    assert np.max(np.abs(loop_function(kin, phi))) < 1e-12
    rates = np.linalg.solve(jac[:, 1:], -jac[:, 0])
    return float(rates[0])


def interior_cranks(kin: PlatformKinematics, n: int = 41) -> np.ndarray:
    lo, hi = kin.invertible_crank
    lo, hi = max(lo, -3.0), min(hi, 3.0)
    return np.linspace(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), n)


@geometry_names
def test_tilt_derivatives_match_finite_differences(name):
    kin = make(name)
    crank = interior_cranks(kin)
    gain, curvature = kin.tilt_derivatives(crank)
    step = 1e-5
    fd_gain = (np.unwrap(kin.tilt(crank + step)) - np.unwrap(kin.tilt(crank - step))) / (2 * step)
    np.testing.assert_allclose(gain, fd_gain, rtol=1e-6, atol=1e-8)
    step = 1e-4
    up, mid, down = kin.tilt(crank + step), kin.tilt(crank), kin.tilt(crank - step)
    fd_curv = wrap_angle(wrap_angle(up - mid) - wrap_angle(mid - down)) / step**2
    np.testing.assert_allclose(curvature, fd_curv, rtol=1e-4, atol=1e-4)


@geometry_names
def test_tilt_derivatives_match_the_implicit_function_theorem(name):
    kin = make(name)
    crank = interior_cranks(kin, 15)
    gain, curvature = kin.tilt_derivatives(crank)
    ift = np.array([-implicit_rate(kin, float(c)) for c in crank])  # θ = -φ2
    np.testing.assert_allclose(gain, ift, rtol=1e-6, atol=1e-8)
    step = 1e-4
    ift_curv = np.array(
        [
            -(implicit_rate(kin, float(c) + step) - implicit_rate(kin, float(c) - step))
            / (2 * step)
            for c in crank
        ]
    )
    np.testing.assert_allclose(curvature, ift_curv, rtol=1e-4, atol=1e-4)


def test_rate_maps_round_trip_and_follow_a_trajectory():
    kin = make('seed_like_below')
    t = np.linspace(0.0, 3.0, 30_001)
    tilt = 0.3 * np.sin(2.0 * t)
    tilt_rate = 0.6 * np.cos(2.0 * t)
    tilt_accel = -1.2 * np.sin(2.0 * t)
    crank, crank_rate, crank_accel = kin.crank_rates(tilt, tilt_rate, tilt_accel)
    dt = t[1] - t[0]
    inner = slice(2, -2)
    np.testing.assert_allclose(crank_rate[inner], np.gradient(crank, dt)[inner], atol=1e-6)
    np.testing.assert_allclose(
        crank_accel[inner], np.gradient(np.gradient(crank, dt), dt)[inner], atol=1e-4
    )
    back_rate, back_accel = kin.tilt_rates(crank, crank_rate, crank_accel)
    np.testing.assert_allclose(back_rate, tilt_rate, atol=1e-12)
    np.testing.assert_allclose(back_accel, tilt_accel, atol=1e-11)


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_angles_raise_instead_of_propagating_nan(bad):
    kin = make('compact_above')
    calls = [
        lambda: kin.forward(bad),
        lambda: kin.forward(np.array([0.0, bad])),
        lambda: kin.crank_from_tilt(bad),
        lambda: kin.tilt_derivatives(bad),
        lambda: kin.head_position(bad, 0.0),
        lambda: kin.head_position(0.0, bad),
        lambda: kin.chair_quaternion(bad, 0.0),
        lambda: kin.crank_rates(bad, 0.0),
    ]
    for call in calls:
        with pytest.raises(UnreachableError, match='non-finite'):
            call()


@pytest.mark.parametrize(
    ('lengths', 'match'),
    [
        ((0.9, 0.5, 0.5, -0.5, 1.22), 'positive length'),
        ((0.9, 0.0, 0.5, 0.5, 1.22), 'positive length'),
        ((math.nan, 0.5, 0.5, 0.5, 1.22), 'positive length'),
        ((0.9, 0.5, 0.5, 0.5, math.inf), 'positive length'),
        ((3.0, 0.5, 0.5, 0.5, 1.22), 'cannot close a loop'),
        ((0.6, 0.5, 0.6, 0.5, 1.22), 'parallelogram'),
        ((1.0, 0.3, 0.8, 0.9, 1.22), 'no neutral pose'),
        ((1.0, 0.3, 1.5, 0.8 - 1e-12, 1.22), 'flat'),  # the pivots on the coupler's line
    ],
)
def test_impossible_geometry_raises_assembly_error(lengths, match):
    with pytest.raises(AssemblyError, match=match):
        PlatformKinematics(LinkageGeometry(*lengths))


def test_geometry_parameters_are_checked_at_the_door():
    with pytest.raises(AssemblyError, match='assembly'):
        LinkageGeometry(0.9, 0.5, 0.5, 0.5, 1.22, assembly='sideways')  # type: ignore[arg-type]
    with pytest.raises(AssemblyError, match=r'missing parameter geometry\.input_crank'):
        LinkageGeometry.from_parameters({'geometry.ground_link': 0.9})
    params = {
        f'geometry.{k}': v
        for k, v in zip(
            ('ground_link', 'input_crank', 'coupler', 'output_crank', 'head_height'),
            (0.5, 0.5, 0.9, 0.5, 1.22),
            strict=True,
        )
    }
    with pytest.raises(AssemblyError, match=r'missing parameter geometry\.assembly'):
        LinkageGeometry.from_parameters(params)  # no default in code: platform.yaml has them
    geometry = LinkageGeometry.from_parameters(
        {**params, 'geometry.assembly': 'below', 'geometry.rod_centre_height': 0.6}
    )
    assert geometry.assembly == 'below' and geometry.coupler == 0.9


# --------------------------------------------------------------------------- 3D
def test_head_position_with_yaw_rotates_about_the_vertical_axis():
    kin = make('seed_like_below')
    crank = np.linspace(-0.3, 0.3, 7)
    at_zero = kin.head_position(0.0, crank)
    for yaw in (-2.5, -0.4, 0.0, 1.0, 3.1):
        expected = Rotation.from_euler('z', yaw).apply(at_zero)
        np.testing.assert_allclose(kin.head_position(yaw, crank), expected, atol=1e-12)
        np.testing.assert_allclose(
            np.linalg.norm(kin.head_position(yaw, crank) - kin.neutral_head_position(), axis=-1),
            kin.head_deviation(crank),
            atol=1e-12,
        )


def test_chair_quaternion_is_unit_and_equals_yaw_then_pitch():
    kin = make('compact_above')
    rng = np.random.default_rng(7)
    lo, hi = kin.crank_limits(ALPHA)
    yaw, crank = rng.uniform(-math.pi, math.pi, 200), rng.uniform(lo, hi, 200)
    quat = kin.chair_quaternion(yaw, crank)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-14)
    tilt = kin.tilt(crank)
    reference = Rotation.from_euler('ZY', np.stack([yaw, tilt], axis=-1)).as_quat()
    same_sign = np.sign(np.sum(reference * quat, axis=-1))[:, None]
    np.testing.assert_allclose(quat, reference * same_sign, atol=1e-12)


def test_positive_tilt_leans_the_operator_forward():
    kin = make('compact_above')
    lo, hi = kin.crank_limits(ALPHA)
    forward_crank = float(kin.crank_from_tilt(0.2))
    assert lo < forward_crank < hi
    head = kin.head_position(0.0, forward_crank)
    up = Rotation.from_quat(kin.chair_quaternion(0.0, forward_crank)).apply([0.0, 0.0, 1.0])
    nose = Rotation.from_quat(kin.chair_quaternion(0.0, forward_crank)).apply([1.0, 0.0, 0.0])
    assert up[0] > 0.0 and nose[2] < 0.0  # chair up leans to +x, the nose dips
    assert head[0] > kin.forward(forward_crank).rod_centre[0]


@pytest.mark.parametrize('name', ['compact_above', 'seed_like_below', 'unequal_above'])
def test_the_head_is_where_the_rod_centre_and_the_chair_orientation_put_it(name):
    kin = make(name)
    lo, hi = kin.invertible_crank
    crank = np.linspace(max(lo, -1.0) + 0.01, min(hi, 1.0) - 0.01, 25)
    g = kin.geometry
    pose = kin.forward(crank)
    for yaw in (0.0, 0.7, -2.0):
        chair = Rotation.from_quat(kin.chair_quaternion(yaw, crank))
        rod = np.stack(
            [
                pose.rod_centre[:, 0],
                np.zeros_like(crank),
                pose.rod_centre[:, 1] + g.rod_centre_height,
            ],
            axis=-1,
        )
        rod = Rotation.from_euler('z', yaw).apply(rod)
        np.testing.assert_allclose(
            kin.head_position(yaw, crank), rod + chair.apply([0.0, 0.0, g.head_height]), atol=1e-12
        )
        # the chair's forward axis runs along the coupler from B to C
        coupler = pose.joint_c - pose.joint_b
        along = np.stack([coupler[:, 0], np.zeros_like(crank), coupler[:, 1]], axis=-1)
        along = Rotation.from_euler('z', yaw).apply(along) / g.coupler
        np.testing.assert_allclose(chair.apply([1.0, 0.0, 0.0]), along, atol=1e-12)


@geometry_names
def test_passive_joints_close_the_loop_as_a_tree(name):
    kin = make(name)
    g = kin.geometry
    crank = interior_cranks(kin, 31)
    coupler_joint, output_joint = kin.passive_joints(crank)
    neutral = kin.forward(0.0)
    rest_bend = float(neutral.phi2 - neutral.phi1)  # B's joint angle at neutral

    def e(angle):
        return np.stack([np.cos(angle), np.sin(angle)], axis=-1)

    phi1 = kin.phi1_neutral + crank
    c_by_crank = (
        kin.pivot_a + g.input_crank * e(phi1) + g.coupler * e(phi1 + rest_bend + coupler_joint)
    )
    c_by_output = kin.pivot_d + g.output_crank * e(float(neutral.phi3) + output_joint)
    np.testing.assert_allclose(c_by_crank, c_by_output, atol=1e-12)
    np.testing.assert_allclose(kin.passive_joints(0.0), [0.0, 0.0], atol=1e-12)


# --------------------------------------------------------------------------- properties
lengths = st.floats(0.1, 2.0, allow_nan=False)


@st.composite
def geometries(draw, equal_cranks: bool = False):
    l0, l1, l2 = draw(lengths), draw(lengths), draw(lengths)
    l3 = l1 if equal_cranks else draw(lengths)
    assembly = draw(st.sampled_from(['above', 'below']))
    try:
        return PlatformKinematics(LinkageGeometry(l0, l1, l2, l3, 1.22, assembly=assembly))
    except AssemblyError:
        assume(False)
        raise  # pragma: no cover


@settings(max_examples=120, deadline=None)
@given(kin=geometries(), fraction=st.floats(0.0, 1.0))
def test_property_loop_closes_and_inverse_undoes_forward(kin, fraction):
    lo, hi = kin.invertible_crank
    crank = lo + 1e-7 + fraction * (hi - lo - 2e-7)
    pose = kin.forward(crank)
    assert loop_residual(kin, pose) < 1e-9
    assert float(kin.crank_from_tilt(pose.tilt)) == pytest.approx(crank, abs=1e-6)


@settings(max_examples=80, deadline=None)
@given(kin=geometries(equal_cranks=True), fraction=st.floats(0.0, 0.95))
def test_property_equal_cranks_mirror_at_opposite_tilts(kin, fraction):
    tilt_lo, tilt_hi = kin.reachable_tilt
    tilt = fraction * min(-tilt_lo, tilt_hi)
    plus, minus = kin.forward(kin.crank_from_tilt(tilt)), kin.forward(kin.crank_from_tilt(-tilt))
    np.testing.assert_allclose(minus.head, plus.head * [-1.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(minus.rod_centre, plus.rod_centre * [-1.0, 1.0], atol=1e-9)


@settings(max_examples=80, deadline=None)
@given(kin=geometries(), fraction=st.floats(0.1, 0.9))
def test_property_gain_matches_finite_difference(kin, fraction):
    lo, hi = kin.invertible_crank
    lo, hi = max(lo, -3.0), min(hi, 3.0)
    crank = lo + fraction * (hi - lo)
    gain, _ = kin.tilt_derivatives(crank)
    step = 1e-6
    fd = float(wrap_angle(kin.tilt(crank + step) - kin.tilt(crank - step))) / (2 * step)
    assert float(gain) == pytest.approx(fd, rel=1e-4, abs=1e-6)


@settings(max_examples=150, deadline=None)
@given(kin=geometries(), crank=st.floats(-10.0, 10.0), tilt=st.floats(-4.0, 4.0))
def test_property_never_nan_either_a_number_or_a_linkage_error(kin, crank, tilt):
    for call in (
        lambda: kin.forward(crank).head,
        lambda: kin.crank_from_tilt(tilt),
        lambda: kin.tilt_derivatives(crank)[0],
        lambda: kin.head_deviation(crank),
    ):
        try:
            value = call()
        except LinkageError:
            continue
        assert np.all(np.isfinite(value))


# --------------------------------------------------------------------------- shipped
def test_shipped_geometry_loads_and_meets_the_head_sphere():
    params = load_parameters()
    kin = shipped()
    lo, hi = kin.crank_limits(float(params['limits.tilt']))
    deviation = kin.head_deviation(np.linspace(lo, hi, 4001))
    assert float(np.max(deviation)) <= float(params['limits.head_radius'])
    assert float(params['limits.head_radius']) == pytest.approx(0.010)
    assert float(params['limits.tilt']) == pytest.approx(ALPHA)
    assert float(params['geometry.head_height']) == pytest.approx(1.22)


# ---------------------------------------------------------------------- scalar pose cache
@settings(max_examples=50, deadline=None)
@given(cranks=st.lists(st.floats(-0.3, 0.3, allow_nan=False), min_size=1, max_size=12))
def test_a_kept_scalar_pose_is_the_pose_a_fresh_solve_gives(cranks):
    kin, fresh = shipped(), shipped()
    for crank in cranks:  # repeats and alternations included
        kept = kin.forward(crank)
        again = kin.forward(crank)
        solved = fresh.forward(np.array([crank]))  # arrays are never kept
        for name, value in vars(kept).items():
            np.testing.assert_array_equal(value, getattr(solved, name)[0], err_msg=name)
            np.testing.assert_array_equal(value, getattr(again, name), err_msg=name)
        assert kin.tilt(crank) == kept.tilt
        np.testing.assert_array_equal(
            kin.head_position(0.3, crank), fresh.head_position(0.3, np.array(crank))
        )


def test_a_kept_pose_cannot_be_changed_by_its_caller():
    kin = shipped()
    pose = kin.forward(0.1)
    with pytest.raises(ValueError, match='read-only'):
        pose.head[0] = 99.0
    array_pose = kin.forward(np.array([0.1]))
    array_pose.head[0, 0] = 99.0  # a caller's own arrays stay writable
    assert kin.forward(0.1).head[0] != 99.0


@pytest.mark.parametrize('lengths', [(2.0, 1.0, 0.1, 1.1), (1.2, 1.0, 0.5, 0.7)])
def test_a_change_point_linkage_is_refused(lengths):
    # Found by hypothesis (the first): shortest + longest = the other two, so the links
    # fold into one line somewhere, where the branch is undefined; forward() then failed
    # at that point inside the range it had claimed.
    with pytest.raises(AssemblyError, match='change-point linkage'):
        PlatformKinematics(LinkageGeometry(*lengths, 1.22, assembly='above'))

"""The seed paper's equations (1)-(13), implemented as printed, against the loop closure.

Each test backs one line of the table in docs/kinematics.md, section "The seed's
equations checked". The ground truth is the pose of spheroplat_ros.core.motion.kinematics, whose
loop closure test_kinematics.py pins to 1e-9 m.

Reading of the seed's frames, the only one under which (12) and (13) can hold:

* Equations (1)-(11) live in a frame F1 with the origin at the input pivot A and the other
  ground pivot D at (-l0, 0) (the x-projection of (2) equals -l0), the coupler on F1's +Y
  side. Equations (12)-(13) live in a frame F2 with Y up and the origin at the neutral rod
  centre S, which is our linkage plane.
* F1 is F2 turned by 180° (about A): a seed angle is our plane angle + π, and the coupler,
  on F1's +Y side, hangs *below* the ground pivots in F2. The seed's linkage is our
  ``assembly='below'`` with l2 > l0, which is also what the square root in (12) needs.
"""

import math

import numpy as np
import pytest

from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics, wrap_angle

L0, L1, L2, H = 0.5, 0.62, 0.9, 1.22  # l2 > l0, equal cranks, as the seed's (12) implies


def below() -> PlatformKinematics:
    return PlatformKinematics(LinkageGeometry(L0, L1, L2, L1, H, assembly='below'))


def above() -> PlatformKinematics:
    return PlatformKinematics(LinkageGeometry(L2, L1, L0, L1, H, assembly='above'))


def seed_frame(kin: PlatformKinematics, crank: np.ndarray) -> dict:
    """The pose in the seed's F1: our plane turned by π about A, angles + π."""
    pose = kin.forward(crank)
    a = kin.pivot_a

    def turn(point):
        return -(np.asarray(point) - a)

    return {
        'phi1': pose.phi1 + math.pi,
        'phi2': pose.phi2 + math.pi,
        'phi3': pose.phi3 + math.pi,
        'B': turn(pose.joint_b),
        'C': turn(pose.joint_c),
        'D': turn(kin.pivot_d),
        'pose': pose,
    }


def angle_of(vector: np.ndarray) -> np.ndarray:
    return np.arctan2(vector[..., 1], vector[..., 0])


def same_angle(a, b, atol=1e-12) -> bool:
    return bool(np.all(np.abs(wrap_angle(np.asarray(a) - np.asarray(b))) < atol))


CRANK = np.linspace(-0.6, 0.6, 61)  # the working range and beyond: ±20° tilt is ±0.3 or so
CRANK_ABOVE = np.linspace(-0.35, 0.35, 61)  # inside that linkage's toggles


# ---- the seed's formulas, as printed --------------------------------------------------
def eq2_residual(l0, l1, phi1, s, phi_s):
    """(2): l1 cos φ1 + S cos(φS - π) = -l0 and l1 sin φ1 + S sin(φS - π) = 0."""
    return (
        l1 * np.cos(phi1) + s * np.cos(phi_s - math.pi) + l0,
        l1 * np.sin(phi1) + s * np.sin(phi_s - math.pi),
    )


def eq3_tan(l0, l1, phi1):
    """(3): tg(φS - 180°) = l1 sin φ1 / (l0 + l1 cos φ1)."""
    return l1 * np.sin(phi1) / (l0 + l1 * np.cos(phi1))


def eq4_phi_s(l0, l1, phi1):
    """(4): φS = π + arctg(l1 sin φ1 / (l0 + l1 cos φ1))."""
    return math.pi + np.arctan(l1 * np.sin(phi1) / (l0 + l1 * np.cos(phi1)))


def eq5_s(l1, phi1, phi_s):
    """(5): S = |-l1 sin φ1 / sin φS|."""
    return np.abs(-l1 * np.sin(phi1) / np.sin(phi_s))


def eq8_phi_3s(l2, l3, s):
    """(8), from (6): φ3S = arccos((l2² - l3² - S²) / (2 l3 S))."""
    return np.arccos((l2**2 - l3**2 - s**2) / (2 * l3 * s))


def eq9_phi_2s(l2, l3, s):
    """(9), from (7): φ2S = arccos((l2² - l3² + S²) / (2 l2 S))."""
    return np.arccos((l2**2 - l3**2 + s**2) / (2 * l2 * s))


def eq12_printed(l0, l1, l2, phi1, phi2):
    """(12) as printed: X_s, Y_s with l1·cos φ1 in Y_s."""
    x = l2 / 2 * np.cos(math.pi - phi2) - l1 * np.cos(phi1) - l0 / 2
    y = math.sqrt(l1**2 - (l2 - l0) ** 2 / 4) - (l2 / 2 * np.sin(phi2) + l1 * np.cos(phi1))
    return x, y


def eq12_with_sine(l0, l1, l2, phi1, phi2):
    """(12) with the y-projection's sine: Y_s = √(l1² - (l2-l0)²/4) - (l2/2 sin φ2 + l1 sin φ1)."""
    x, _ = eq12_printed(l0, l1, l2, phi1, phi2)
    y = math.sqrt(l1**2 - (l2 - l0) ** 2 / 4) - (l2 / 2 * np.sin(phi2) + l1 * np.sin(phi1))
    return x, y


def eq13(x_s, y_s, h, phi2):
    """(13): X_H = X_s + h sin φ2, Y_H = Y_s + h cos(π - φ2)."""
    return x_s + h * np.sin(phi2), y_s + h * np.cos(math.pi - phi2)


# ---- the frame reading ----------------------------------------------------------------
def test_seed_frame_f1_puts_d_at_minus_l0_and_the_coupler_on_plus_y():
    f1 = seed_frame(below(), CRANK)
    np.testing.assert_allclose(f1['D'], [-L0, 0.0], atol=1e-15)
    assert np.all(f1['B'][:, 1] > 0.0) and np.all(f1['C'][:, 1] > 0.0)
    # (1): l1 + S = l0 with S the vector B -> D
    s_vec = f1['D'] - f1['B']
    l1_vec = L1 * np.stack([np.cos(f1['phi1']), np.sin(f1['phi1'])], axis=-1)
    np.testing.assert_allclose(
        l1_vec + s_vec, np.broadcast_to([-L0, 0.0], s_vec.shape), atol=1e-12
    )


# ---- (2)-(5): the loop ABD ------------------------------------------------------------
def test_eq2_holds_only_with_phi_s_the_angle_of_d_to_b():
    f1 = seed_frame(below(), CRANK)
    s_vec = f1['D'] - f1['B']
    s = np.hypot(s_vec[:, 0], s_vec[:, 1])
    d_to_b = angle_of(-s_vec)
    rx, ry = eq2_residual(L0, L1, f1['phi1'], s, d_to_b)
    assert np.max(np.abs(rx)) < 1e-12 and np.max(np.abs(ry)) < 1e-12
    # ... but (4), and with it (10)-(11), give the angle of B -> D: π away. Put into (2),
    # the x-projection misses by 2(l0 + l1 cos φ1), about 1 m here.
    rx, ry = eq2_residual(L0, L1, f1['phi1'], s, eq4_phi_s(L0, L1, f1['phi1']))
    np.testing.assert_allclose(rx, 2 * (L0 + L1 * np.cos(f1['phi1'])), atol=1e-12)
    assert np.min(np.abs(rx)) > 0.5


def test_eq3_holds_for_either_direction_of_s():
    f1 = seed_frame(below(), CRANK)
    s_vec = f1['D'] - f1['B']
    for phi_s in (angle_of(s_vec), angle_of(-s_vec)):
        np.testing.assert_allclose(
            np.tan(phi_s - math.pi), eq3_tan(L0, L1, f1['phi1']), rtol=1e-10
        )


def test_eq4_is_the_angle_of_b_to_d_only_while_l0_plus_l1_cos_phi1_is_positive():
    f1 = seed_frame(below(), CRANK)
    s_vec = f1['D'] - f1['B']
    assert np.all(L0 + L1 * np.cos(f1['phi1']) > 0.0)  # true over the working range
    assert same_angle(eq4_phi_s(L0, L1, f1['phi1']), angle_of(s_vec))
    # Over a full turn of a longer crank, arctg (not atan2) flips by π where
    # l0 + l1 cos φ1 < 0: the direction of B -> D then needs the quadrant that arctg drops.
    l0, l1 = 0.5, 0.8
    phi1 = np.linspace(-math.pi + 0.01, math.pi - 0.01, 721)
    b_to_d = angle_of(np.stack([-l0 - l1 * np.cos(phi1), -l1 * np.sin(phi1)], axis=-1))
    wrong = np.abs(wrap_angle(eq4_phi_s(l0, l1, phi1) - b_to_d)) > 1e-9
    np.testing.assert_array_equal(wrong, l0 + l1 * np.cos(phi1) < 0.0)
    assert same_angle(eq4_phi_s(l0, l1, phi1[wrong]) + math.pi, b_to_d[wrong])


def test_eq5_holds_except_where_sin_phi1_vanishes():
    f1 = seed_frame(below(), CRANK)
    s_vec = f1['D'] - f1['B']
    s = np.hypot(s_vec[:, 0], s_vec[:, 1])
    np.testing.assert_allclose(eq5_s(L1, f1['phi1'], eq4_phi_s(L0, L1, f1['phi1'])), s, rtol=1e-12)
    # At φ1 = 0 (B on the ground line) (5) is 0/0: in floating point sin φS = sin π is
    # 1.2e-16, so it returns S = 0, where the distance is l0 + l1 (law of cosines).
    at_zero = eq5_s(L1, np.float64(0.0), eq4_phi_s(L0, L1, np.float64(0.0)))
    assert abs(float(at_zero)) < 1e-12
    assert math.sqrt(L0**2 + L1**2 + 2 * L0 * L1 * math.cos(0.0)) == pytest.approx(L0 + L1)


# ---- (6)-(11): the triangle BCD -------------------------------------------------------
def test_eq6_eq8_phi_3s_is_the_exterior_angle_at_d():
    f1 = seed_frame(below(), CRANK)
    d_to_b, d_to_c = f1['B'] - f1['D'], f1['C'] - f1['D']
    s = np.hypot(d_to_b[:, 0], d_to_b[:, 1])
    interior = np.abs(wrap_angle(angle_of(d_to_c) - angle_of(d_to_b)))
    phi_3s = eq8_phi_3s(L2, L1, s)
    np.testing.assert_allclose(phi_3s, math.pi - interior, atol=1e-12)
    # (6) itself, with that exterior angle: l2² = l3² + S² + 2 l3 S cos φ3S
    np.testing.assert_allclose(L1**2 + s**2 + 2 * L1 * s * np.cos(phi_3s), L2**2, rtol=1e-12)
    # with the interior angle, as a plain law of cosines would have it, (6) fails (it
    # misses by 4·l3·S·cos, which only vanishes where the angle at D is square)
    assert np.max(np.abs(L1**2 + s**2 + 2 * L1 * s * np.cos(interior) - L2**2)) > 0.5


def test_eq7_eq9_phi_2s_is_the_interior_angle_at_b():
    f1 = seed_frame(below(), CRANK)
    b_to_d, b_to_c = f1['D'] - f1['B'], f1['C'] - f1['B']
    s = np.hypot(b_to_d[:, 0], b_to_d[:, 1])
    interior = np.abs(wrap_angle(angle_of(b_to_c) - angle_of(b_to_d)))
    np.testing.assert_allclose(eq9_phi_2s(L2, L1, s), interior, atol=1e-12)
    np.testing.assert_allclose(L2**2 + s**2 - 2 * L2 * s * np.cos(interior), L1**2, rtol=1e-12)


def test_eq10_eq11_give_the_coupler_and_output_angles_on_the_plus_y_branch():
    f1 = seed_frame(below(), CRANK)
    s_vec = f1['D'] - f1['B']
    s = np.hypot(s_vec[:, 0], s_vec[:, 1])
    phi_s = eq4_phi_s(L0, L1, f1['phi1'])
    assert same_angle(phi_s - eq9_phi_2s(L2, L1, s), f1['phi2'])  # (10)
    assert same_angle(phi_s - eq8_phi_3s(L2, L1, s), f1['phi3'])  # (11)


def test_eq10_eq11_miss_the_other_branch():
    # Our 'above' assembly turned into F1 puts the coupler on F1's -Y side: there the
    # signs in (10)-(11) must flip (φ2 = φS + φ2S, φ3 = φS + φ3S).
    f1 = seed_frame(above(), CRANK_ABOVE)
    s_vec = f1['D'] - f1['B']
    s = np.hypot(s_vec[:, 0], s_vec[:, 1])
    phi_s = angle_of(s_vec)
    assert np.all(f1['B'][:, 1] < 0.0)
    assert not same_angle(phi_s - eq9_phi_2s(L0, L1, s), f1['phi2'], atol=1e-3)
    assert same_angle(phi_s + eq9_phi_2s(L0, L1, s), f1['phi2'])
    assert same_angle(phi_s + eq8_phi_3s(L0, L1, s), f1['phi3'])


# ---- (12)-(13): rod centre and head, in F2 = our linkage plane ------------------------
def test_eq12_as_printed_fails_even_at_neutral():
    f1 = seed_frame(below(), np.array([0.0]))
    x, y = eq12_printed(L0, L1, L2, f1['phi1'], f1['phi2'])
    assert abs(float(x[0])) < 1e-12
    # Y_s(neutral) = √(l1² - (l2-l0)²/4) - l1 cos φ1 = y0 - (l2 - l0)/2, not 0
    y0 = math.sqrt(L1**2 - (L2 - L0) ** 2 / 4)
    assert float(y[0]) == pytest.approx(y0 + (L0 - L2) / 2, abs=1e-12)
    assert abs(float(y[0])) > 0.1


def test_eq12_x_holds_and_y_holds_once_cos_phi1_is_read_as_sin_phi1():
    kin = below()
    f1 = seed_frame(kin, CRANK)
    rod = f1['pose'].rod_centre
    x_p, y_p = eq12_printed(L0, L1, L2, f1['phi1'], f1['phi2'])
    np.testing.assert_allclose(x_p, rod[:, 0], atol=1e-12)
    assert np.max(np.abs(y_p - rod[:, 1])) > 0.1
    x_s, y_s = eq12_with_sine(L0, L1, L2, f1['phi1'], f1['phi2'])
    np.testing.assert_allclose(x_s, rod[:, 0], atol=1e-12)
    np.testing.assert_allclose(y_s, rod[:, 1], atol=1e-12)


def test_eq12_is_for_the_hanging_assembly_only():
    # The square root in (12) is the pivots' height above S, signed for pivots above the
    # coupler. For the coupler above the pivots (l2 < l0 there), Y_s misses by 2·y0.
    kin = above()
    f1 = seed_frame(kin, CRANK_ABOVE)
    y0 = math.sqrt(L1**2 - (L0 - L2) ** 2 / 4)
    _, y_s = eq12_with_sine(L2, L1, L0, f1['phi1'], f1['phi2'])  # l0 and l2 swapped here
    np.testing.assert_allclose(y_s - f1['pose'].rod_centre[:, 1], 2 * y0, atol=1e-12)


def test_eq12_assumes_equal_cranks():
    kin = PlatformKinematics(LinkageGeometry(L0, L1, L2, L1 + 0.05, H, assembly='below'))
    f1 = seed_frame(kin, np.array([0.0]))
    x_s, y_s = eq12_with_sine(L0, L1, L2, f1['phi1'], f1['phi2'])
    assert math.hypot(float(x_s[0]), float(y_s[0])) > 0.01  # neutral S is not at the origin


def test_eq13_holds_with_cos_pi_minus_phi2():
    kin = below()
    f1 = seed_frame(kin, CRANK)
    pose = f1['pose']
    x_h, y_h = eq13(pose.rod_centre[:, 0], pose.rod_centre[:, 1], H, f1['phi2'])
    np.testing.assert_allclose(x_h, pose.head[:, 0], atol=1e-12)
    np.testing.assert_allclose(y_h, pose.head[:, 1], atol=1e-12)
    # the seed's φ2 is near π at neutral, so cos(π - φ2) ≈ +1 puts H above S
    assert same_angle(f1['phi2'][30], math.pi)
    # chained from (12) with the sine, the seed's head is ours
    x_s, y_s = eq12_with_sine(L0, L1, L2, f1['phi1'], f1['phi2'])
    np.testing.assert_allclose(
        np.stack(eq13(x_s, y_s, H, f1['phi2']), axis=-1), pose.head, atol=1e-12
    )

"""Kinematics of the spherical motion platform: a four-bar on a turntable.

Conventions (see ``docs/kinematics.md`` for the derivation and the seed's equations):

* **Linkage plane**: x horizontal (the operator's forward direction), y up; the origin is
  the connecting rod's centre S at the neutral (upright) position, as in the seed.
  Plane angles are measured counter-clockwise from +x, in rad.
* **Links** (the seed's Fig. 2): ground link A-D of length l0, input crank A-B (l1),
  connecting rod / coupler B-C (l2), output crank D-C (l3). A (the input pivot) is the
  rear pivot, at negative x. φ1, φ2, φ3 are the plane angles of A→B, B→C and D→C.
* **Assembly**: ``'above'`` puts the coupler above the ground pivots, ``'below'`` hangs it
  beneath them. With the cranks' lines meeting above the coupler, the coupler swings like
  a pendulum about a point near the head, which is what holds the head still.
* **Chair tilt** θ (rad) is the chair's pitch about the turntable's +y axis (REP 103, y
  left): positive leans the operator's head forward (nose down). θ = -φ2 (the coupler is
  horizontal at neutral); the head is at distance h along the coupler's upward normal.
* **Joint ``crank``** (rad) is the input crank's angle relative to its neutral angle:
  ``crank = φ1 - φ1_neutral``, so 0 is upright. **Joint ``yaw``** ψ (rad) turns the
  turntable, and with it the linkage plane, about base_link's +z axis.
* **base_link**: on the yaw axis at the turntable's top surface, z up. The linkage plane's
  (x, y) maps to the turntable frame's (x, z), lifted by ``rod_centre_height``.

Everything is vectorised: scalars give numpy scalars, arrays give arrays of the same
shape. Angles the linkage cannot reach raise :class:`UnreachableError`, never NaN.

>>> kin = PlatformKinematics(LinkageGeometry(0.9, 0.5, 0.5, 0.5, 1.22))
>>> round(float(kin.tilt(kin.crank_from_tilt(0.2))), 12)
0.2
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spheroplat_ros.core.parameters import ParameterSpec

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
Assembly = Literal['above', 'below']

#: The joints a motor drives, ``yaw`` and ``crank`` (conventions above), in the order
#: of platform/setpoint, of the drives and of every per-drive tuple.
ACTIVE_JOINTS = ('yaw', 'crank')
#: The joints of the closed chain that follow from the crank
#: (:meth:`PlatformKinematics.passive_joints`).
PASSIVE_JOINTS = ('coupler', 'output_crank')
#: Every joint of ``joint_states`` and of the URDF, in this order.
JOINT_NAMES = ACTIVE_JOINTS + PASSIVE_JOINTS


#: The link lengths and the head height of :class:`LinkageGeometry`, as ``geometry.<name>``.
LENGTHS = ('ground_link', 'input_crank', 'coupler', 'output_crank', 'head_height')


def _length(name: str, text: str) -> ParameterSpec:
    return ParameterSpec(f'geometry.{name}', float, 'm', text, 1e-3, 10.0, read_only=True)


#: ``geometry.*``: the four-bar, as ``spheroplat synth`` writes it (read-only in every node:
#: changing it under a moving platform makes no sense).
GEOMETRY_PARAMETERS: tuple[ParameterSpec, ...] = (
    _length('ground_link', 'l0: distance between the ground pivots A and D'),
    _length('input_crank', 'l1: input crank A-B, driven by the crank motor'),
    _length('coupler', 'l2: connecting rod (coupler) B-C that carries the chair'),
    _length('output_crank', 'l3: output crank D-C'),
    _length('head_height', "h: rod centre S to the operator's head centre H (cochlea)"),
    ParameterSpec(
        'geometry.assembly',
        str,
        '',
        'the coupler above the ground pivots A-D, or hanging below them',
        choices=('above', 'below'),
        read_only=True,
    ),
    ParameterSpec(
        'geometry.rod_centre_height',
        float,
        'm',
        'neutral rod centre above base_link (the turntable top)',
        -10.0,
        10.0,
        read_only=True,
    ),
)

#: Largest |cos| of the transmission angle accepted inside the working range; past it
#: the linkage is so close to a toggle that dθ/dφ1 is ill-conditioned.
_TOGGLE_MARGIN = 1e-9

#: Samples per side used to bracket the ends of the invertible crank interval (where the
#: cranks are parallel and dθ/dφ1 = 0) before refining them with bisection.
_MONOTONE_SAMPLES = 512


class LinkageError(ValueError):
    """Base class of the kinematics errors."""


class AssemblyError(LinkageError):
    """A geometry that cannot be assembled (no closed loop at the neutral position)."""


class UnreachableError(LinkageError):
    """A crank angle or a tilt that the linkage cannot reach on its assembly branch."""


def _as_array(value: ArrayLike) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise UnreachableError(f'non-finite angle: {value!r}')
    return array


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles (rad) to the half-open interval [-π, π)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def _pair(x: FloatArray, y: FloatArray) -> FloatArray:
    """Stack two same-shape arrays on a new last axis (cheaper than np.stack for scalars)."""
    out = np.empty((*np.shape(x), 2))
    out[..., 0] = x
    out[..., 1] = y
    return out


def _unit(angle: FloatArray) -> FloatArray:
    return _pair(np.cos(angle), np.sin(angle))


@dataclass(frozen=True)
class LinkageGeometry:
    """Link lengths of the four-bar (m) and the head's height above the rod centre (m).

    ``rod_centre_height`` (m) places the neutral rod centre above base_link.
    """

    ground_link: float
    input_crank: float
    coupler: float
    output_crank: float
    head_height: float
    assembly: Assembly = 'above'
    rod_centre_height: float = 0.6

    def __post_init__(self) -> None:
        lengths = {name: getattr(self, name) for name in LENGTHS}
        for name, value in lengths.items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise AssemblyError(
                    f'geometry.{name} must be a positive length in m, got {value!r}'
                )
        if self.assembly not in ('above', 'below'):
            raise AssemblyError(
                f"geometry.assembly must be 'above' or 'below', got {self.assembly!r}"
            )
        if not math.isfinite(self.rod_centre_height):
            raise AssemblyError('geometry.rod_centre_height must be finite')
        sides = sorted([self.ground_link, self.input_crank, self.coupler, self.output_crank])
        if sides[3] >= sides[0] + sides[1] + sides[2]:
            raise AssemblyError(
                f'links {sides} cannot close a loop: the longest is not shorter than the '
                'sum of the other three'
            )

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> LinkageGeometry:
        """Build from flat parameters (``geometry.ground_link``, ...), as in platform.yaml."""
        try:
            values = {name: float(params[f'geometry.{name}']) for name in LENGTHS}
            assembly = params['geometry.assembly']
            rod_centre_height = float(params['geometry.rod_centre_height'])
        except KeyError as exc:
            raise AssemblyError(f'missing parameter {exc.args[0]}') from exc
        return cls(**values, assembly=assembly, rod_centre_height=rod_centre_height)


def solve_fourbar(
    pivot_a: ArrayLike,
    pivot_d: ArrayLike,
    input_crank: float,
    coupler: float,
    output_crank: float,
    phi1: ArrayLike,
    branch: int,
) -> tuple[FloatArray, FloatArray]:
    """Position analysis of a general planar four-bar: φ1 -> (φ2, φ3), rad.

    ``pivot_a``/``pivot_d`` are the ground pivots (m); ``branch`` (+1 or -1) picks the
    assembly: the side of the diagonal B-D on which C lies. Raises
    :class:`UnreachableError` where the loop does not close.
    """
    a = np.asarray(pivot_a, dtype=np.float64)
    d = np.asarray(pivot_d, dtype=np.float64)
    phi1 = _as_array(phi1)
    b = a + input_crank * _unit(phi1)
    diagonal = d - b
    s = np.hypot(diagonal[..., 0], diagonal[..., 1])
    phi_s = np.arctan2(diagonal[..., 1], diagonal[..., 0])
    with np.errstate(divide='ignore', invalid='ignore'):
        cos_gamma = (coupler**2 + s**2 - output_crank**2) / (2.0 * coupler * s)
    bad = ~(np.abs(cos_gamma) <= 1.0)
    if np.any(bad):
        first = np.asarray(phi1)[bad].ravel()[0] if np.ndim(phi1) else float(phi1)
        raise UnreachableError(
            f'the loop does not close at input angle φ1 = {float(first):.6f} rad'
        )
    phi2 = phi_s + branch * np.arccos(cos_gamma)
    c = b + coupler * _unit(phi2)
    phi3 = np.arctan2(c[..., 1] - d[..., 1], c[..., 0] - d[..., 0])
    return phi2, phi3


@dataclass(frozen=True)
class LinkagePose:
    """The linkage at given crank angles; arrays broadcast over the input's shape.

    Points are ``(..., 2)`` arrays (m) in the linkage plane; angles in rad.
    """

    crank: FloatArray  #: joint angle, φ1 - φ1_neutral
    phi1: FloatArray  #: input crank plane angle A→B
    phi2: FloatArray  #: coupler plane angle B→C
    phi3: FloatArray  #: output crank plane angle D→C
    joint_b: FloatArray  #: input crank / coupler joint B
    joint_c: FloatArray  #: coupler / output crank joint C
    rod_centre: FloatArray  #: S, centre of B-C
    head: FloatArray  #: H, the operator's head centre
    tilt: FloatArray  #: chair pitch θ about +y, positive forward


class PlatformKinematics:
    """Forward, inverse and differential kinematics of the platform.

    The neutral pose is the symmetric one with the coupler horizontal; its rod centre is
    the origin of the linkage plane and its head the point ``(0, h)``.
    """

    def __init__(self, geometry: LinkageGeometry) -> None:
        self.geometry = g = geometry
        # The last scalar pose: a state node asks for the tilt, head, quaternion, rates
        # and passive joints of one crank angle in turn, each through forward().
        self._last_scalar_pose: tuple[float, LinkagePose] | None = None
        # Neutral: coupler horizontal at height y0 above the ground line, B and C placed so
        # that |A-B| = l1 and |D-C| = l3. With the ground pivots at (∓l0/2, 0) and the
        # coupler's left end at x = xb: (xb + l0/2)² + y0² = l1², (xb + l2 - l0/2)² + y0² = l3².
        # Subtracting gives xb in closed form; equal cranks give xb = -l2/2 (symmetric).
        half = g.ground_link / 2.0
        # u = xb + l0/2 from the difference of the two circle equations (k = l2 - l0):
        # u² - (u + k)² = l1² - l3²  =>  u = -(l1² - l3² + k²) / (2k); equal cranks: xb = -l2/2.
        k = g.coupler - g.ground_link
        if math.isclose(k, 0.0, abs_tol=1e-12):
            raise AssemblyError('l0 = l2 makes a parallelogram: the coupler never tilts')
        u = -(g.input_crank**2 - g.output_crank**2 + k**2) / (2.0 * k)
        xb = u - half
        height_sq = g.input_crank**2 - u**2
        if height_sq <= 0.0:
            raise AssemblyError(
                f'no neutral pose with a horizontal coupler: l0={g.ground_link}, '
                f'l1={g.input_crank}, l2={g.coupler}, l3={g.output_crank}'
            )
        if height_sq <= (1e-6 * max(g.ground_link, g.input_crank, g.coupler)) ** 2:
            raise AssemblyError(
                'the neutral pose is flat: the ground pivots lie on the coupler line, '
                'a singular position from which the linkage cannot be driven'
            )
        links = sorted((g.ground_link, g.input_crank, g.coupler, g.output_crank))
        if math.isclose(links[0] + links[3], links[1] + links[2], rel_tol=1e-9):
            # Grashof's change point: somewhere in its motion all four links lie in one
            # line, where the assembly branch is undefined and the chair could flip to the
            # other one. (Found by hypothesis: l0 = 2, l1 = 1, l2 = 0.1, l3 = 1.1.)
            raise AssemblyError(
                f'a change-point linkage (shortest + longest = the other two: '
                f'{links[0]:g} + {links[3]:g} = {links[1]:g} + {links[2]:g}): its links '
                'fold into one line, where the assembly branch is undefined'
            )
        y0 = math.sqrt(height_sq) * (1.0 if g.assembly == 'above' else -1.0)
        centre_x = xb + g.coupler / 2.0
        #: Ground pivots A and D in the linkage plane (m).
        self.pivot_a = np.array([-half - centre_x, -y0])
        self.pivot_d = np.array([half - centre_x, -y0])
        b0 = np.array([-g.coupler / 2.0, 0.0])
        ab = b0 - self.pivot_a
        #: Absolute plane angle φ1 of the input crank at neutral (rad).
        self.phi1_neutral = math.atan2(ab[1], ab[0])
        # The FK branch that reproduces the neutral pose, and the IK root that matches it.
        self.branch = 1 if y0 > 0.0 else -1
        phi2, _ = solve_fourbar(
            self.pivot_a,
            self.pivot_d,
            g.input_crank,
            g.coupler,
            g.output_crank,
            self.phi1_neutral,
            self.branch,
        )
        if abs(float(wrap_angle(phi2))) > 1e-9:
            raise AssemblyError('internal: neutral pose does not close')  # pragma: no cover
        self._ik_sign = self._find_ik_sign()
        self._reach = self._reachable_interval()
        self._full_turn = self._reach == (-math.pi, math.pi)
        if abs(float(self._parallel_cranks(np.float64(0.0)))) < 1e-12:
            raise AssemblyError(
                'the cranks are parallel at neutral: the chair cannot tilt both ways from there'
            )
        self._neutral_pose = self.forward(0.0)

    # ------------------------------------------------------------------ position
    def forward(self, crank: ArrayLike) -> LinkagePose:
        """Forward kinematics: crank joint angle(s) (rad) -> :class:`LinkagePose`.

        The pose of the last scalar angle is kept, with its arrays read-only, and returned
        again for the same angle.
        """
        scalar = isinstance(crank, float)
        if scalar:
            last = self._last_scalar_pose
            if last is not None and last[0] == crank:
                return last[1]
        pose = self._forward(_as_array(crank))
        if scalar:
            for value in vars(pose).values():
                if isinstance(value, np.ndarray):
                    value.flags.writeable = False
            self._last_scalar_pose = (float(crank), pose)  # type: ignore[arg-type]
        return pose

    def _forward(self, crank: FloatArray) -> LinkagePose:
        self._check_reachable(crank)
        g = self.geometry
        phi1 = self.phi1_neutral + crank
        phi2, phi3 = solve_fourbar(
            self.pivot_a, self.pivot_d, g.input_crank, g.coupler, g.output_crank, phi1, self.branch
        )
        b = self.pivot_a + g.input_crank * _unit(phi1)
        c = b + g.coupler * _unit(phi2)
        s = 0.5 * (b + c)
        normal = _pair(-np.sin(phi2), np.cos(phi2))
        head = s + g.head_height * normal
        return LinkagePose(crank, phi1, phi2, phi3, b, c, s, head, -wrap_angle(phi2))

    def tilt(self, crank: ArrayLike) -> FloatArray:
        """Chair tilt θ (rad) at crank joint angle(s) (rad)."""
        return self.forward(crank).tilt

    def crank_from_tilt(self, tilt: ArrayLike) -> FloatArray:
        """Inverse kinematics in closed form: chair tilt θ (rad) -> crank joint angle (rad).

        With the coupler angle φ2 = -θ known, C = A + l1·e(φ1) + l2·e(φ2) must lie at l3
        from D: w·e(φ1) = (l3² - l1² - |w|²) / (2 l1) with w = A - D + l2·e(φ2), one cosine
        equation in φ1 whose root on this assembly's branch is returned.
        """
        tilt = _as_array(tilt)
        (crank_lo, crank_hi), (tilt_lo, tilt_hi) = self._invertible
        outside = (tilt < tilt_lo - 1e-12) | (tilt > tilt_hi + 1e-12)
        if np.any(outside):
            bad = tilt[outside].ravel()[0] if np.ndim(tilt) else float(tilt)
            raise UnreachableError(
                f'tilt {float(bad):.6f} rad is outside the reachable tilt range '
                f'[{tilt_lo:.6f}, {tilt_hi:.6f}] rad'
            )
        cos_term, alpha = self._ik_terms(tilt)
        phi1 = alpha + self._ik_sign * np.arccos(np.clip(cos_term, -1.0, 1.0))
        # The representative of φ1 - φ1_neutral (mod 2π) inside the invertible interval,
        # which is shorter than a turn and may reach past ±π.
        middle = 0.5 * (crank_lo + crank_hi)
        crank = middle + wrap_angle(phi1 - self.phi1_neutral - middle)
        self._check_reachable(crank)
        return crank

    def _ik_terms(self, tilt: ArrayLike) -> tuple[FloatArray, FloatArray]:
        g = self.geometry
        tilt = np.asarray(tilt, dtype=np.float64)
        w = (self.pivot_a - self.pivot_d) + g.coupler * _unit(-tilt)
        rho = np.hypot(w[..., 0], w[..., 1])
        k = (g.output_crank**2 - g.input_crank**2 - rho**2) / (2.0 * g.input_crank)
        return k / rho, np.arctan2(w[..., 1], w[..., 0])

    def _find_ik_sign(self) -> int:
        cos_term, alpha = self._ik_terms(np.float64(0.0))
        for sign in (1, -1):
            phi1 = alpha + sign * np.arccos(np.clip(cos_term, -1.0, 1.0))
            if abs(float(wrap_angle(phi1 - self.phi1_neutral))) < 1e-9:
                return sign
        raise AssemblyError('internal: no inverse root at neutral')  # pragma: no cover

    # ------------------------------------------------------------------ range
    def _reachable_interval(self) -> tuple[float, float]:
        """Crank joint interval, around neutral, on which the loop closes (rad).

        The loop closes while the diagonal |D - B| lies in [|l2 - l3|, l2 + l3]; with
        |D - B|² = |D - A|² + l1² - 2 l1 (D - A)·e(φ1) that bounds cos(φ1 - β) in closed form.
        """
        g = self.geometry
        ad = self.pivot_d - self.pivot_a
        dist = float(np.hypot(*ad))
        beta = math.atan2(ad[1], ad[0])
        lo_s, hi_s = abs(g.coupler - g.output_crank), g.coupler + g.output_crank

        def cos_of(s: float) -> float:
            return (dist**2 + g.input_crank**2 - s**2) / (2.0 * g.input_crank * dist)

        # cos(φ1 - β) must lie in [cos_of(hi_s), cos_of(lo_s)]; |φ1 - β| in [δ_lo, δ_hi].
        c_hi = min(1.0, cos_of(lo_s))
        c_lo = max(-1.0, cos_of(hi_s))
        delta_min, delta_max = math.acos(c_hi), math.acos(c_lo)
        offset = float(wrap_angle(self.phi1_neutral - beta))
        side = 1.0 if offset >= 0.0 else -1.0
        if delta_min <= 0.0 and delta_max >= math.pi:
            return (-math.pi, math.pi)  # a full-turn crank
        # Working interval (in |φ1 - β|) on the neutral's side of the ground line.
        ends = sorted([side * delta_min - offset, side * delta_max - offset])
        if delta_min <= 0.0:
            # The range crosses φ1 = β: continuous through it to the mirror bound.
            ends = sorted([-side * delta_max - offset, side * delta_max - offset])
        elif delta_max >= math.pi:
            ends = sorted([side * delta_min - offset, side * (2 * math.pi - delta_min) - offset])
        return (ends[0], ends[1])

    @property
    def reachable_crank(self) -> tuple[float, float]:
        """(lowest, highest) crank joint angle (rad) at which the linkage assembles.

        ``(-π, π)`` means a crank that turns fully (then any angle is accepted); otherwise
        the ends are the toggle positions and the interval may reach past ±π.
        """
        return self._reach

    @property
    def invertible_crank(self) -> tuple[float, float]:
        """(lowest, highest) crank joint angle (rad) on which the tilt is monotonic.

        The interval around neutral that ends where the cranks are parallel (dθ/dcrank = 0,
        a tilt extremum) or at a toggle; :meth:`crank_from_tilt` returns angles in it.
        """
        return self._invertible[0]

    @property
    def reachable_tilt(self) -> tuple[float, float]:
        """(lowest, highest) chair tilt θ (rad) that :meth:`crank_from_tilt` accepts.

        The image of :attr:`invertible_crank`: every tilt in it has exactly one crank angle
        on the neutral pose's monotonic piece of the motion.

        >>> kin = PlatformKinematics(LinkageGeometry(0.9, 0.5, 0.5, 0.5, 1.22))
        >>> lo, hi = kin.reachable_tilt
        >>> bool(lo < -0.35 and hi > 0.35)
        True
        """
        return self._invertible[1]

    def _parallel_cranks(self, crank: ArrayLike) -> FloatArray:
        """sin(φ3 - φ1): zero where the cranks are parallel, i.e. where dθ/dφ1 = 0."""
        pose = self.forward(crank)
        return np.sin(pose.phi3 - pose.phi1)

    @functools.cached_property
    def _invertible(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Crank interval (rad) of the monotonic piece through neutral, and its tilts (rad).

        On each side of neutral: the first zero of sin(φ3 - φ1) before the toggle (or
        within a turn for a full-turn crank), bracketed on a grid and refined by bisection.
        A full-turn crank whose cranks are never parallel (a drag link: the coupler turns
        fully too) gives one turn, (-π, π), for both.
        """
        lo, hi = self._reach
        if self._full_turn:
            lo, hi = -2.0 * math.pi, 2.0 * math.pi
        start = float(self._parallel_cranks(np.float64(0.0)))
        ends = []
        for end in (hi - 2.0 * _TOGGLE_MARGIN, lo + 2.0 * _TOGGLE_MARGIN):
            grid = np.linspace(0.0, end, _MONOTONE_SAMPLES + 1)
            values = self._parallel_cranks(grid)
            flips = np.flatnonzero(np.sign(values) != np.sign(start))
            if flips.size == 0:
                if self._full_turn:  # the coupler turns fully with the crank
                    return (-math.pi, math.pi), (-math.pi, math.pi)
                ends.append(end)
                continue
            inner, outer = float(grid[flips[0] - 1]), float(grid[flips[0]])
            for _ in range(60):  # bisection to the last bit of the bracket
                middle = 0.5 * (inner + outer)
                if np.sign(float(self._parallel_cranks(np.float64(middle)))) == np.sign(start):
                    inner = middle
                else:
                    outer = middle
            ends.append(inner)
        crank_hi, crank_lo = ends
        tilts = self.tilt(np.array([crank_lo, crank_hi]))
        logger.debug(
            'invertible crank [%.6f, %.6f] rad, tilt [%.6f, %.6f] rad',
            crank_lo,
            crank_hi,
            float(np.min(tilts)),
            float(np.max(tilts)),
        )
        return (crank_lo, crank_hi), (float(np.min(tilts)), float(np.max(tilts)))

    def crank_limits(self, tilt_limit: float) -> tuple[float, float]:
        """(lowest, highest) crank joint angle (rad) that keeps |θ| <= ``tilt_limit`` (rad)."""
        ends = self.crank_from_tilt(np.array([-tilt_limit, tilt_limit]))
        return float(np.min(ends)), float(np.max(ends))

    def _check_reachable(self, crank: FloatArray) -> None:
        if self._full_turn:
            return
        lo, hi = self._reach
        margin = _TOGGLE_MARGIN
        if np.any((crank < lo + margin) | (crank > hi - margin)):
            bad = (
                crank[(crank < lo + margin) | (crank > hi - margin)].ravel()[0]
                if np.ndim(crank)
                else float(crank)
            )
            raise UnreachableError(
                f'crank angle {float(bad):.6f} rad is outside the reachable range '
                f'[{lo:.6f}, {hi:.6f}] rad'
            )

    # ------------------------------------------------------------------ derivatives
    def tilt_derivatives(self, crank: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(dθ/dcrank, d²θ/dcrank²) at crank joint angle(s), dimensionless and 1/rad.

        From the derivatives of the loop l1·e(φ1) + l2·e(φ2) - l3·e(φ3) = const,
        projected on e(φ3) and e(φ2) to eliminate the unknown rates (docs/kinematics.md).
        """
        pose = self.forward(crank)
        g = self.geometry
        p1, p2, p3 = pose.phi1, pose.phi2, pose.phi3
        sin23 = np.sin(p2 - p3)
        d2 = g.input_crank * np.sin(p3 - p1) / (g.coupler * sin23)
        d3 = g.input_crank * np.sin(p2 - p1) / (g.output_crank * sin23)
        dd2 = (
            g.input_crank * np.cos(p1 - p3)
            + g.coupler * d2**2 * np.cos(p2 - p3)
            - g.output_crank * d3**2
        ) / (g.coupler * np.sin(p3 - p2))
        return -d2, -dd2

    def tilt_rates(
        self, crank: ArrayLike, crank_rate: ArrayLike, crank_accel: ArrayLike = 0.0
    ) -> tuple[FloatArray, FloatArray]:
        """Chair tilt rate (rad/s) and acceleration (rad/s²) from the crank's."""
        gain, curvature = self.tilt_derivatives(crank)
        rate = np.asarray(crank_rate, dtype=np.float64)
        accel = np.asarray(crank_accel, dtype=np.float64)
        return gain * rate, curvature * rate**2 + gain * accel

    def crank_rates(
        self, tilt: ArrayLike, tilt_rate: ArrayLike, tilt_accel: ArrayLike = 0.0
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Crank joint angle (rad), rate (rad/s) and acceleration (rad/s²) for a tilt motion."""
        crank = self.crank_from_tilt(tilt)
        gain, curvature = self.tilt_derivatives(crank)
        rate = np.asarray(tilt_rate, dtype=np.float64) / gain
        accel = (np.asarray(tilt_accel, dtype=np.float64) - curvature * rate**2) / gain
        return crank, rate, accel

    # ------------------------------------------------------------------ 3D
    def _to_base(self, yaw: ArrayLike, plane_points: FloatArray) -> FloatArray:
        yaw = _as_array(yaw)
        x, z = plane_points[..., 0], plane_points[..., 1] + self.geometry.rod_centre_height
        return np.stack([np.cos(yaw) * x, np.sin(yaw) * x, z + 0.0 * yaw], axis=-1)

    def head_position(self, yaw: ArrayLike, crank: ArrayLike) -> FloatArray:
        """Head centre H in base_link (m), ``(..., 3)``, for yaw ψ and crank angles (rad)."""
        return self._to_base(yaw, self.forward(crank).head)

    def neutral_head_position(self) -> FloatArray:
        """Head centre at the neutral pose in base_link (m)."""
        return np.array([0.0, 0.0, self.geometry.rod_centre_height + self.geometry.head_height])

    def head_deviation(self, crank: ArrayLike) -> FloatArray:
        """Distance (m) of the head centre from its neutral point; yaw does not move it."""
        head = self.forward(crank).head
        return np.hypot(head[..., 0], head[..., 1] - self.geometry.head_height)

    def chair_quaternion(self, yaw: ArrayLike, crank: ArrayLike) -> FloatArray:
        """Chair orientation in base_link as a unit quaternion ``(..., 4)`` in (x, y, z, w).

        The rotation is Rz(ψ)·Ry(θ): turntable yaw, then the chair's pitch in the plane.
        """
        yaw = _as_array(yaw)
        theta = self.tilt(crank)
        cy, sy = np.cos(yaw / 2.0), np.sin(yaw / 2.0)
        cp, sp = np.cos(theta / 2.0), np.sin(theta / 2.0)
        return np.stack([-sy * sp, cy * sp, sy * cp, cy * cp], axis=-1)

    def passive_joints(self, crank: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(coupler, output_crank) passive joint angles (rad), zero at neutral.

        ``coupler`` is the rod's angle relative to the input crank at B, ``output_crank``
        the output crank's plane angle at D, each minus its neutral value, so that a URDF
        tree base → crank → coupler (and base → output crank) closes the loop.
        """
        pose = self.forward(crank)
        neutral = self._neutral_pose
        coupler = wrap_angle((pose.phi2 - pose.phi1) - (neutral.phi2 - neutral.phi1))
        output = wrap_angle(pose.phi3 - neutral.phi3)
        return coupler, output

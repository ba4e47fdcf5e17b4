"""Synthesis of the platform's four-bar: the most compact linkage that holds the head still.

The requirement (the seed paper): while the chair tilts to ±α (20°), the operator's head
centre H, at h = 1.22 m above the connecting rod's centre S, stays inside a sphere of
radius r (10 mm) about its neutral position; the cranks are equal (l1 = l3); the linkage
should be compact and need little motor power. See ``docs/synthesis.md`` for the
definitions used here and the trade-off found.

Design variables, per assembly (``'above'``: coupler above the ground pivots, ``'below'``:
hanging beneath them): the ground link l0, the coupler l2 and the height y0 (m) of the
ground pivots from the coupler at neutral, which gives the cranks l1 = l3 =
√(y0² + ((l2 - l0)/2)²) and makes every candidate assemble. Each candidate is scored by

* ``head_deviation`` (m): the worst distance of H from its neutral point over |θ| <= α;
* the **envelope** (m): width and height of the axis-aligned rectangle, in the linkage
  plane, that holds every link (A-D, A-B, B-C, D-C) at every tilt in [-α, α]; its area
  (m²) is the compactness to minimise;
* the **static crank torque** (N·m) that holds a payload of mass m whose centre of mass is
  ``com_height`` above S along the chair's up axis, by virtual work τ = m·g·dy_com/dφ1
  (positive τ turns the input crank towards increasing φ1, counter-clockwise in the plane);
* the **gravity power** (W) m·g·(dy_com/dθ)·θ̇ at a stated tilt rate θ̇.

The search is a vectorised grid over the three variables followed, for each of a set of
head-deviation budgets ε, by ``scipy.optimize.minimize`` (SLSQP) on the envelope area
subject to the deviation staying below ε: the ε-constraint method, whose optima form the
Pareto front of envelope against head deviation. The design for r is the front's point at
ε = r, checked again with :class:`~spheroplat_ros.core.motion.kinematics.PlatformKinematics`.

>>> req = Requirements()
>>> geometry = geometry_from_variables(0.1, 0.93, 1.09, 'below', req.head_height)
>>> design = evaluate(geometry, req)
>>> 0.009 < design.head_deviation < 0.0102
True
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from spheroplat_ros.core.motion.kinematics import (
    Assembly,
    AssemblyError,
    LinkageError,
    LinkageGeometry,
    PlatformKinematics,
)
from spheroplat_ros.core.physics import STANDARD_GRAVITY

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

ASSEMBLIES: tuple[Assembly, ...] = ('above', 'below')
#: What each assembly looks like, in words (reports and plots).
ASSEMBLY_TEXT: dict[str, str] = {
    'above': 'coupler above the ground pivots',
    'below': 'coupler hanging below the ground pivots',
}

#: Head-deviation budgets ε (m) at which the Pareto front is sampled, besides r itself.
PARETO_BUDGETS = (0.003, 0.005, 0.0075, 0.015, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3)

#: Grid points per design variable in the seeding search.
GRID_POINTS = 22

#: Tilt samples used inside the optimiser (the final check uses ``Requirements.samples``).
OPTIMISER_SAMPLES = 41

#: Largest rho / (2 l1) accepted (1 is the crank aligned with the diagonal, a dead point).
_IK_MARGIN = 1.0 - 1e-6

#: The optimiser aims this fraction below each budget, so that the exact check (denser
#: samples, refined maximum) lands inside it.
_BUDGET_AIM = 1.0 - 1e-4

#: Least |l2 - l0| as a fraction of ``min_link``: l2 = l0 is a parallelogram that never tilts.
_MIN_TRAPEZOID = 0.1


@dataclass(frozen=True)
class Requirements:
    """What the linkage must do and the limits of the search (SI units: m, rad, kg, s).

    ``min_link`` keeps every link, the ground link included, long enough for its
    bearings; ``min_transmission`` keeps the angle between the coupler and each crank
    away from the dead points (0 and π) over the whole tilt range.
    """

    head_height: float = 1.22  #: h, m: rod centre S to head centre H
    tilt_limit: float = math.radians(20.0)  #: α, rad
    head_radius: float = 0.010  #: r, m
    min_link: float = 0.10  #: m, shortest link (pivot spacing included)
    max_link: float = 2.0  #: m, longest link
    min_transmission: float = math.radians(30.0)  #: rad
    payload_mass: float = 120.0  #: kg, seat plus operator
    com_height: float = 0.5  #: m, payload centre of mass above S along the chair's up axis
    tilt_rate: float = 0.5  #: rad/s, for the power figure
    samples: int = 401  #: tilt samples over [-α, α] in the final check

    def __post_init__(self) -> None:
        for name in (
            'head_height',
            'tilt_limit',
            'head_radius',
            'min_link',
            'max_link',
            'payload_mass',
            'tilt_rate',
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be positive and finite, got {value!r}')
        if not self.min_link < self.max_link:
            raise ValueError('min_link must be shorter than max_link')
        if not 0.0 <= self.min_transmission < math.pi / 2:
            raise ValueError('min_transmission must lie in [0, π/2) rad')
        if not math.isfinite(self.com_height):
            raise ValueError('com_height must be finite')
        if self.tilt_limit >= math.pi / 2:
            raise ValueError('tilt_limit must be below π/2 rad')
        if self.samples < 3:
            raise ValueError('samples must be at least 3')


@dataclass(frozen=True)
class Design:
    """One linkage and its scores over the tilt range ±α (m, rad, N·m, W)."""

    geometry: LinkageGeometry
    head_deviation: float  #: m, worst |H - H0| over |θ| <= α
    envelope_width: float  #: m
    envelope_height: float  #: m
    crank_torque: tuple[float, float]  #: N·m holding torque at θ = -α and θ = +α
    peak_torque: float  #: N·m, largest |τ| over |θ| <= α
    motor_power: float  #: W, largest gravity power over |θ| <= α at the stated tilt rate
    min_transmission: float  #: rad, smallest coupler-crank angle (folded to [0, π/2])
    crank_range: tuple[float, float]  #: rad, crank joint angles at θ = ∓α

    @property
    def envelope_area(self) -> float:
        """Area (m²) of the rectangle swept by the links."""
        return self.envelope_width * self.envelope_height


@dataclass(frozen=True)
class SynthesisResult:
    """The chosen design and the Pareto front of each assembly (sorted by deviation)."""

    design: Design
    requirements: Requirements
    pareto: dict[str, list[Design]] = field(default_factory=dict)


# ----------------------------------------------------------------------------- geometry
def geometry_from_variables(
    ground_link: float,
    coupler: float,
    pivot_height: float,
    assembly: Assembly,
    head_height: float,
    rod_centre_height: float = 0.6,
) -> LinkageGeometry:
    """Equal-crank geometry from (l0, l2, y0) in m; y0 is the pivots' distance from S.

    >>> g = geometry_from_variables(0.3, 0.9, 0.4, 'below', 1.22)
    >>> round(g.input_crank, 6), g.output_crank == g.input_crank
    (0.5, True)
    """
    crank = math.hypot(pivot_height, (coupler - ground_link) / 2.0)
    return LinkageGeometry(
        ground_link,
        crank,
        coupler,
        crank,
        head_height,
        assembly=assembly,
        rod_centre_height=rod_centre_height,
    )


def variables_from_geometry(geometry: LinkageGeometry) -> tuple[float, float, float]:
    """(l0, l2, y0) in m of an equal-crank geometry; inverse of :func:`geometry_from_variables`."""
    half_gap = (geometry.coupler - geometry.ground_link) / 2.0
    return (
        geometry.ground_link,
        geometry.coupler,
        math.sqrt(max(geometry.input_crank**2 - half_gap**2, 0.0)),
    )


# ----------------------------------------------------------------------------- batch model
@dataclass(frozen=True)
class _Batch:
    """Equal-crank linkages (leading axes) at tilts (last axis), from the closed form."""

    tilt: FloatArray
    crank_length: FloatArray
    pivot_a: FloatArray  # (..., 1, 2)
    pivot_d: FloatArray
    joint_b: FloatArray  # (..., n, 2)
    joint_c: FloatArray
    head: FloatArray
    ik_ratio: FloatArray  # rho / (2 l1), must stay below 1
    cos_transmission: FloatArray  # |cos| of the coupler/output-crank angle at C
    branch_ok: FloatArray  # bool: C stays on the neutral side of B-D


def _batch(
    ground_link: ArrayLike,
    coupler: ArrayLike,
    pivot_height: ArrayLike,
    assembly: Assembly,
    head_height: float,
    tilt: FloatArray,
) -> _Batch:
    """Vectorised pose of equal-crank linkages at the given tilts (rad).

    With the coupler's direction u = e(-θ) known, the loop |A + l1·e(φ1) + l2·u - D| = l1
    gives cos(φ1 - ∠w) = -|w| / (2 l1) with w = A - D + l2·u: one arccos, whose root is
    fixed by the neutral pose (σ = sign of l2 - l0, times +1 above and -1 below).
    """
    l0, l2, y0 = (
        np.asarray(v, dtype=np.float64)[..., None] for v in (ground_link, coupler, pivot_height)
    )
    side = 1.0 if assembly == 'above' else -1.0  # pivots at y = -side·y0
    l1 = np.hypot(y0, (l2 - l0) / 2.0)
    zeros = np.zeros_like(l0 + l2 + y0)
    ax, ay, dx = -l0 / 2.0 + zeros, -side * y0 + zeros, l0 / 2.0 + zeros
    ux, uy = np.cos(tilt), -np.sin(tilt)
    wx, wy = -l0 + l2 * ux, l2 * uy
    ratio = np.hypot(wx, wy) / (2.0 * l1)
    sigma = side * np.sign(l2 - l0)
    phi1 = np.arctan2(wy, wx) + sigma * np.arccos(np.clip(-ratio, -1.0, 1.0))
    bx, by = ax + l1 * np.cos(phi1), ay + l1 * np.sin(phi1)
    cx, cy = bx + l2 * ux, by + l2 * uy
    sx, sy = bx + 0.5 * l2 * ux, by + 0.5 * l2 * uy
    hx, hy = sx - head_height * uy, sy + head_height * ux
    # C lies left of B->D (cross > 0) above the pivots and right of it below them
    cross = (dx - bx) * (cy - by) - (ay - by) * (cx - bx)
    cos_mu = np.abs(((cx - dx) * ux + (cy - ay) * uy) / l1)
    return _Batch(
        tilt=tilt,
        crank_length=l1[..., 0],
        pivot_a=np.stack([ax, ay], axis=-1),
        pivot_d=np.stack([dx, ay], axis=-1),
        joint_b=np.stack([bx, by], axis=-1),
        joint_c=np.stack([cx, cy], axis=-1),
        head=np.stack([hx, hy], axis=-1),
        ik_ratio=ratio,
        cos_transmission=cos_mu,
        branch_ok=np.sign(cross) == side,
    )


def _batch_scores(batch: _Batch, head_height: float) -> dict[str, NDArray[Any]]:
    """Per-linkage deviation (m), envelope (m), validity and transmission (rad)."""
    head_offset = batch.head - np.array([0.0, head_height])
    deviation = np.max(np.hypot(head_offset[..., 0], head_offset[..., 1]), axis=-1)
    points = np.concatenate([batch.joint_b, batch.joint_c, batch.pivot_a, batch.pivot_d], axis=-2)
    width = np.max(points[..., 0], axis=-1) - np.min(points[..., 0], axis=-1)
    height = np.max(points[..., 1], axis=-1) - np.min(points[..., 1], axis=-1)
    valid = np.all(batch.ik_ratio < _IK_MARGIN, axis=-1) & np.all(batch.branch_ok, axis=-1)
    transmission = np.arccos(np.clip(np.max(batch.cos_transmission, axis=-1), 0.0, 1.0))
    return {
        'deviation': deviation,
        'width': width,
        'height': height,
        'valid': valid,
        'transmission': transmission,
    }


# ----------------------------------------------------------------------------- exact check
def crank_torque(
    kin: PlatformKinematics, crank: ArrayLike, payload_mass: float, com_height: float
) -> FloatArray:
    """Return the static torque (N·m) on the input crank that holds the payload still.

    The payload's centre of mass sits ``com_height`` (m) above S along the chair's up
    axis: y_com = S_y + c·cos θ. By virtual work, gravity does -m·g·δy_com and the motor
    τ·δφ1, so τ = m·g·dy_com/dφ1 with dy_com/dφ1 = dS_y/dφ1 - c·sin θ·dθ/dφ1.

    >>> kin = PlatformKinematics(LinkageGeometry(0.9, 0.5, 0.5, 0.5, 1.22))
    >>> abs(float(crank_torque(kin, 0.0, 100.0, 0.5))) < 1e-9  # upright: no torque
    True
    """
    pose = kin.forward(crank)
    gain, _ = kin.tilt_derivatives(crank)
    g = kin.geometry
    # S = A + l1·e(φ1) + (l2/2)·e(φ2), φ2 = -θ: dS_y/dφ1 = l1 cos φ1 - (l2/2) cos φ2 · dθ/dφ1
    rod_rate_y = g.input_crank * np.cos(pose.phi1) - 0.5 * g.coupler * np.cos(pose.phi2) * gain
    com_rate_y = rod_rate_y - com_height * np.sin(pose.tilt) * gain
    return payload_mass * STANDARD_GRAVITY * com_rate_y


def _max_deviation(kin: PlatformKinematics, lo: float, hi: float, samples: int) -> float:
    """Worst head deviation (m) on the crank interval: a dense grid, then a local refine."""
    crank = np.linspace(lo, hi, samples)
    deviation = kin.head_deviation(crank)
    k = int(np.argmax(deviation))
    best = float(deviation[k])
    if 0 < k < samples - 1:
        result = optimize.minimize_scalar(
            lambda c: -float(kin.head_deviation(c)),
            bounds=(float(crank[k - 1]), float(crank[k + 1])),
            method='bounded',
            options={'xatol': 1e-12},
        )
        best = max(best, -float(result.fun))
    return best


def evaluate(geometry: LinkageGeometry, requirements: Requirements) -> Design:
    """Score one geometry (any crank lengths) over |θ| <= α with the kinematics core.

    Raises :class:`~spheroplat_ros.core.motion.kinematics.LinkageError` if ±α is out of reach.
    """
    req = requirements
    kin = PlatformKinematics(geometry)
    lo, hi = kin.crank_limits(req.tilt_limit)
    at_minus, at_plus = (
        float(c) for c in kin.crank_from_tilt(np.array([-req.tilt_limit, req.tilt_limit]))
    )
    crank = np.linspace(lo, hi, req.samples)
    pose = kin.forward(crank)
    points = np.concatenate([pose.joint_b, pose.joint_c, kin.pivot_a[None], kin.pivot_d[None]])
    torque = crank_torque(kin, crank, req.payload_mass, req.com_height)
    gain, _ = kin.tilt_derivatives(crank)
    # P = τ·dφ1/dt = τ·θ̇ / (dθ/dφ1): the power gravity asks of the motor at tilt rate θ̇
    power = torque * req.tilt_rate / gain
    coupler = pose.joint_c - pose.joint_b
    cos_mu = []
    for crank_end, pivot in ((pose.joint_b, kin.pivot_a), (pose.joint_c, kin.pivot_d)):
        arm = crank_end - pivot
        cos_mu.append(
            np.abs(np.sum(arm * coupler, axis=-1))
            / (np.hypot(arm[:, 0], arm[:, 1]) * geometry.coupler)
        )
    end_torque = crank_torque(kin, np.array([at_minus, at_plus]), req.payload_mass, req.com_height)
    return Design(
        geometry=geometry,
        head_deviation=_max_deviation(kin, lo, hi, req.samples),
        envelope_width=float(np.ptp(points[:, 0])),
        envelope_height=float(np.ptp(points[:, 1])),
        crank_torque=(float(end_torque[0]), float(end_torque[1])),
        peak_torque=float(np.max(np.abs(torque))),
        motor_power=float(np.max(np.abs(power))),
        min_transmission=float(np.arccos(min(1.0, float(np.max(cos_mu))))),
        crank_range=(at_minus, at_plus),
    )


def design_table(design: Design, tilt_limit: float, rows: int = 41) -> list[dict[str, Any]]:
    """Rows evenly spanning θ in [-α, α]: crank φ1 (absolute, rad), θ, S and H (m).

    Plane coordinates: x horizontal (forward), y up, origin at the neutral rod centre.
    """
    kin = PlatformKinematics(design.geometry)
    tilt = np.linspace(-tilt_limit, tilt_limit, rows)
    pose = kin.forward(kin.crank_from_tilt(tilt))
    return [
        {
            'crank': float(pose.phi1[k]),
            'crank_joint': float(pose.crank[k]),
            'tilt': float(tilt[k]),
            'rod_centre': [float(v) for v in pose.rod_centre[k]],
            'head': [float(v) for v in pose.head[k]],
        }
        for k in range(rows)
    ]


# ----------------------------------------------------------------------------- search
def _bounds(req: Requirements) -> list[tuple[float, float]]:
    return [(req.min_link, req.max_link)] * 3


def _grid(assembly: Assembly, req: Requirements) -> tuple[FloatArray, dict[str, NDArray[Any]]]:
    """Scores of a GRID_POINTS³ grid over (l0, l2, y0), geometric in each variable."""
    axis = np.geomspace(req.min_link, req.max_link, GRID_POINTS)
    variables = np.stack(
        [v.ravel() for v in np.meshgrid(axis, axis, axis, indexing='ij')], axis=-1
    )
    tilt = np.linspace(-req.tilt_limit, req.tilt_limit, OPTIMISER_SAMPLES)
    batch = _batch(
        variables[:, 0], variables[:, 1], variables[:, 2], assembly, req.head_height, tilt
    )
    scores = _batch_scores(batch, req.head_height)
    l0, l2 = variables[:, 0], variables[:, 1]
    crank = batch.crank_length
    scores['valid'] &= (
        (scores['transmission'] >= req.min_transmission)
        & (crank <= req.max_link)
        & (np.abs(l2 - l0) >= _MIN_TRAPEZOID * req.min_link)
    )
    return variables, scores


class _Problem:
    """SLSQP form of 'least envelope area with head deviation <= ε' for one assembly.

    Unknowns z = (l0, l2, y0, half width, top, bottom) (m): the envelope enters through
    smooth epigraph constraints (every link end inside the rectangle) rather than through
    non-smooth max/min, so that SLSQP sees smooth functions only.
    """

    def __init__(self, assembly: Assembly, req: Requirements) -> None:
        self.assembly = assembly
        self.req = req
        self.tilt = np.linspace(-req.tilt_limit, req.tilt_limit, OPTIMISER_SAMPLES)
        self._cache: dict[bytes, _Batch] = {}

    def pose(self, z: FloatArray) -> _Batch:
        key = z[:3].tobytes()
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = _batch(
                z[0], z[1], z[2], self.assembly, self.req.head_height, self.tilt
            )
        return self._cache[key]

    @staticmethod
    def objective(z: FloatArray) -> float:
        return float(2.0 * z[3] * (z[4] - z[5]))

    def _deviation_sq(self, z: FloatArray) -> FloatArray:
        head = self.pose(z).head - np.array([0.0, self.req.head_height])
        return head[:, 0] ** 2 + head[:, 1] ** 2

    def _limits(self, z: FloatArray) -> FloatArray:
        """Dead points, transmission, longest crank, no parallelogram: all >= 0."""
        req = self.req
        batch = self.pose(z)
        cos_min = math.cos(req.min_transmission)
        return np.concatenate(
            [
                (_IK_MARGIN - batch.ik_ratio) * 10.0,
                (cos_min**2 - batch.cos_transmission**2) * 10.0,
                [
                    (req.max_link - float(batch.crank_length)) / req.min_link,
                    (abs(z[1] - z[0]) - _MIN_TRAPEZOID * req.min_link) / req.min_link,
                ],
            ]
        )

    def constraints(self, z: FloatArray, budget: float) -> FloatArray:
        req = self.req
        batch = self.pose(z)
        points = np.concatenate([batch.joint_b, batch.joint_c, batch.pivot_a, batch.pivot_d])
        return np.concatenate(
            [
                (z[3] - np.abs(points[:, 0])) / req.min_link,
                (z[4] - points[:, 1]) / req.min_link,
                (points[:, 1] - z[5]) / req.min_link,
                1.0 - self._deviation_sq(z) / budget**2,
                self._limits(z),
            ]
        )

    def stillest(self, variables: Sequence[float]) -> tuple[float, float, float]:
        """(l0, l2, y0) of the least head deviation, whatever the envelope.

        Nelder-Mead on the sampled worst deviation (m), plus a penalty (m) where a limit
        of :meth:`_limits` is broken: a max of smooth functions, which SLSQP handles badly.
        """

        def worst(x: FloatArray) -> float:
            z = np.array([*x, 0.0, 0.0, 0.0])
            broken = float(np.sum(np.maximum(-self._limits(z), 0.0)))
            return math.sqrt(float(np.max(self._deviation_sq(z)))) + broken

        result = optimize.minimize(
            worst,
            np.asarray(variables, dtype=np.float64),
            method='Nelder-Mead',
            bounds=_bounds(self.req),
            options={'xatol': 1e-7, 'fatol': 1e-9, 'maxiter': 2000},
        )
        logger.debug(
            'Nelder-Mead %s stillest: %s after %d iterations',
            self.assembly,
            result.message,
            result.nit,
        )
        return self._outcome(result, variables)

    def start(self, variables: Sequence[float]) -> FloatArray:
        """Return the unknowns for (l0, l2, y0), the rectangle fitted tightly around them."""
        z = np.array([*variables, 0.0, 0.0, 0.0])
        batch = self.pose(z)
        points = np.concatenate([batch.joint_b, batch.joint_c, batch.pivot_a, batch.pivot_d])
        z[3] = float(np.max(np.abs(points[:, 0])))
        z[4], z[5] = float(np.max(points[:, 1])), float(np.min(points[:, 1]))
        return z

    def solve(self, variables: Sequence[float], budget: float) -> tuple[float, float, float]:
        bounds = [*_bounds(self.req), (0.0, None), (None, None), (None, None)]
        result = optimize.minimize(
            self.objective,
            self.start(variables),
            method='SLSQP',
            bounds=bounds,
            constraints=[
                {'type': 'ineq', 'fun': self.constraints, 'args': (budget * _BUDGET_AIM,)}
            ],
            options={'maxiter': 300, 'ftol': 1e-10},
        )
        logger.debug(
            'SLSQP %s ε=%.4f: %s after %d iterations',
            self.assembly,
            budget,
            result.message,
            result.nit,
        )
        return self._outcome(result, variables)

    @staticmethod
    def _outcome(
        result: optimize.OptimizeResult, start: Sequence[float]
    ) -> tuple[float, float, float]:
        """Return the optimum's (l0, l2, y0), or the start where the optimiser failed."""
        chosen = result.x[:3] if result.success else start
        l0, l2, y0 = (float(v) for v in chosen)
        return l0, l2, y0


def _checked(
    assembly: Assembly, variables: Sequence[float], req: Requirements, rod_centre_height: float
) -> Design | None:
    """Score a candidate exactly; None if it breaks a limit of the search."""
    l0, l2, y0 = variables
    try:
        geometry = geometry_from_variables(
            l0, l2, y0, assembly, req.head_height, rod_centre_height
        )
    except LinkageError:
        return None
    return _within_limits(geometry, req)


def _within_limits(geometry: LinkageGeometry, req: Requirements) -> Design | None:
    """Score a geometry exactly; None if it breaks a limit of the search."""
    try:
        design = evaluate(geometry, req)
    except LinkageError:
        return None
    lengths = (geometry.ground_link, geometry.input_crank, geometry.coupler)
    slack = 1e-9
    if min(lengths) < req.min_link - slack or max(lengths) > req.max_link + slack:
        return None
    if design.min_transmission < req.min_transmission - 1e-6:
        return None
    return design


def _pareto_filter(designs: Iterable[Design]) -> list[Design]:
    """Keep the designs no other design beats in both deviation and envelope area."""
    ordered = sorted(designs, key=lambda d: (d.head_deviation, d.envelope_area))
    front: list[Design] = []
    for design in ordered:
        if not front or design.envelope_area < front[-1].envelope_area - 1e-12:
            front.append(design)
    return front


def pareto_front(
    assembly: Assembly, req: Requirements, budgets: Iterable[float], rod_centre_height: float = 0.6
) -> list[Design]:
    """Least-envelope designs of one assembly for each head-deviation budget ε (m).

    The front also holds the assembly's stillest design (least deviation at any size),
    its end towards small deviations.
    """
    variables, scores = _grid(assembly, req)
    if not np.any(scores['valid']):
        return []
    problem = _Problem(assembly, req)
    area = scores['width'] * scores['height']
    found: list[Design] = []
    seed = int(np.argmin(np.where(scores['valid'], scores['deviation'], np.inf)))
    stillest = _checked(assembly, problem.stillest(variables[seed]), req, rod_centre_height)
    if stillest is not None:
        found.append(stillest)
    for budget in sorted(set(budgets)):
        if stillest is not None and budget < stillest.head_deviation:
            continue
        within = scores['valid'] & (scores['deviation'] <= budget)
        # the least-area grid point within the budget, else the stillest one
        k = int(np.argmin(np.where(within, area, np.inf))) if np.any(within) else seed
        candidate = _checked(assembly, problem.solve(variables[k], budget), req, rod_centre_height)
        if candidate is not None and candidate.head_deviation <= budget * (1.0 + 1e-6):
            found.append(candidate)
    return _pareto_filter(found)


def round_design(design: Design, req: Requirements, resolution: float) -> Design:
    """Round l0, l1 = l3 and l2 to a grid of ``resolution`` (m) while still meeting r.

    Of the 2³ roundings up or down, the least-area one that keeps the head deviation <= r
    and every limit; the design itself where none does (or ``resolution`` <= 0).

    >>> req = Requirements()
    >>> d = evaluate(geometry_from_variables(0.1, 0.9, 1.09, 'below', 1.22), req)
    >>> r = round_design(d, replace(req, head_radius=0.0103), 0.001)
    >>> round(r.geometry.input_crank * 1000, 6).is_integer() and r.head_deviation <= 0.0103
    True
    """
    if resolution <= 0.0:
        return design
    g = design.geometry
    options = []
    for l0, l1, l2 in itertools.product(
        *[
            (
                round(math.floor(v / resolution) * resolution, 12),
                round(math.ceil(v / resolution) * resolution, 12),
            )
            for v in (g.ground_link, g.input_crank, g.coupler)
        ]
    ):
        try:
            geometry = replace(g, ground_link=l0, input_crank=l1, coupler=l2, output_crank=l1)
        except LinkageError:
            continue
        candidate = _within_limits(geometry, req)
        if candidate is not None and candidate.head_deviation <= req.head_radius:
            options.append(candidate)
    return min(options, key=lambda d: d.envelope_area, default=design)


#: Budgets, as fractions of r, tried in turn until a rounded design still meets r.
_ROUNDING_AIMS = (1.0, 0.998, 0.995, 0.99, 0.98, 0.96, 0.93, 0.9)


def _rounded_within(
    design: Design, req: Requirements, resolution: float, rod_centre_height: float
) -> Design:
    """Re-optimise at slightly tighter budgets until the rounded lengths still meet r."""
    assembly = design.geometry.assembly
    problem = _Problem(assembly, req)
    seed = variables_from_geometry(design.geometry)
    for aim in _ROUNDING_AIMS:
        candidate = _checked(
            assembly, problem.solve(seed, req.head_radius * aim), req, rod_centre_height
        )
        if candidate is None:
            continue
        rounded = round_design(candidate, req, resolution)
        if rounded is not candidate:
            return rounded
    logger.warning('no rounding to %.4f m meets r; keeping the unrounded lengths', resolution)
    return design


def synthesise(
    requirements: Requirements,
    assemblies: Iterable[Assembly] = ASSEMBLIES,
    budgets: Iterable[float] = PARETO_BUDGETS,
    rod_centre_height: float = 0.6,
    resolution: float = 0.0,
) -> SynthesisResult:
    """Find the most compact linkage meeting r and α, and each assembly's Pareto front.

    The chosen design is the least-area point, over all assemblies, with head deviation
    <= r, with its lengths rounded to ``resolution`` (m, 0: not rounded) where that still
    meets r; raises :class:`~spheroplat_ros.core.motion.kinematics.AssemblyError` if none meets it.
    """
    req = requirements
    fronts = {
        a: pareto_front(a, req, [*budgets, req.head_radius], rod_centre_height) for a in assemblies
    }
    meeting = [
        d for front in fronts.values() for d in front if d.head_deviation <= req.head_radius
    ]
    if not meeting:
        stillest = min(
            (d for f in fronts.values() for d in f), key=lambda d: d.head_deviation, default=None
        )
        best = 'none' if stillest is None else f'{stillest.head_deviation * 1e3:.1f} mm'
        raise AssemblyError(
            f'no linkage within links [{req.min_link}, {req.max_link}] m keeps the head within '
            f'{req.head_radius * 1e3:.1f} mm over ±{math.degrees(req.tilt_limit):.1f}° '
            f'(stillest found: {best})'
        )
    design = min(meeting, key=lambda d: d.envelope_area)
    if resolution > 0.0:
        design = _rounded_within(design, req, resolution, rod_centre_height)
    logger.info(
        'chosen %s linkage: l0=%.4f l1=%.4f l2=%.4f m, deviation %.2f mm',
        design.geometry.assembly,
        design.geometry.ground_link,
        design.geometry.input_crank,
        design.geometry.coupler,
        design.head_deviation * 1e3,
    )
    return SynthesisResult(
        design=design, requirements=req, pareto={str(a): f for a, f in fronts.items()}
    )

"""The least perceived f_x error that any tilt-coordination controller can reach.

Without a translational joint, the platform renders a longitudinal specific force only
by tilting the chair: F = −g·sin θ. Whatever the algorithm (the washout, the MPC, a
future one), its tilt obeys the same limits, so the perceived f_x error that
:func:`spheroplat_ros.core.runs.evaluation.evaluate` scores has a floor. This module
computes it, as one convex QP (OSQP) per question:

* **clairvoyant** (:func:`least_error`): the whole motion known in advance;
* **onset hidden** (``hidden_until``): the plan must stay at rest until the motion
  starts (the controller cannot know *when* a braking begins), and may know everything
  after that, including when it ends;
* **causal over a family** (:func:`least_causal_error`): motions that agree up to some
  time and then differ (a step held 2, 4, …, 16 s; brakings from different speeds).
  A controller that cannot see the future must make the same plan for all of them as
  long as their inputs agree: the plans are tied together up to the moment their inputs
  first differ (non-anticipativity, as in multi-stage stochastic programming).
  The optimum is the best that any controller can do on that family, averaged over it.

**The relaxation.** The decision variable is the force F (m/s²) at knots
``knot_period`` s apart, linear between them, with

    |F| ≤ g·sin α,   |Ḟ| ≤ g·θ̇_max,   |F̈| ≤ g·(θ̈_max + sin α·θ̇_max²)

(α = ``limits.tilt``, θ̇_max, θ̈_max = ``cueing.tilt_rate_limit``,
``cueing.tilt_acceleration_limit``). Every tilt trajectory within the cueing's limits
gives an F within these (Ḟ = −g·cos θ·θ̇, F̈ = −g·(cos θ·θ̈ − sin θ·θ̇²)), and its
samples at the knots are such a plan, so the optimum is a lower bound on every real
controller's error, up to a few thousandths of a m/s²: between two knots a real F
leaves the chord by at most F̈_max·h²/8 (0.0007 m/s² at h = 40 ms), the error is
sampled at the knots, and the head's own acceleration on the platform is left out
(below 0.02 m/s² in the built-in manoeuvres, see docs/cueing.md); together they put
the model's score of the washout's own tilt within 0.0021 m/s² of the evaluator's on
every motion of the standard set (tested to 0.005 m/s²). The ties hold up to the
moment the inputs first differ: the controller is credited with reacting at once (the
node reacts an output period later, through an interpolation over one input
interval), which can only lower the bound.

The error is the evaluator's: the otolith model (:data:`OTOLITH`, Young & Meiry) of F
minus the perceived vehicle f_x, the latter computed exactly as the evaluator does (the
vehicle held on the output grid, filtered at the output rate), both sampled at the
knots; the otolith's first-order-hold discretisation is exact for F linear between
knots. :func:`model_error` scores any given force plan through the same model.

>>> from spheroplat_ros.core.config import load_parameters
>>> from spheroplat_ros.core.runs.manoeuvres import step
>>> envelope = TiltEnvelope.from_parameters(load_parameters())
>>> clairvoyant = least_error(step(), envelope)
>>> onset_hidden = least_error(step(), envelope, hidden_until=onset_index(step(), envelope))
>>> round(clairvoyant.rms_error, 2), round(onset_hidden.rms_error, 2)
(0.23, 0.45)
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
from numpy.typing import NDArray
from scipy import signal, sparse

from spheroplat_ros.core.cueing.perception import OTOLITH, perceived_specific_force
from spheroplat_ros.core.cueing.washout import CueingConfig
from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.core.runs.evaluation import vehicle_on_grid
from spheroplat_ros.core.runs.manoeuvres import VehicleMotion, braking_stop, step

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: Knot spacing of the force plan, in output periods (10 × 4 ms = 40 ms at 250 Hz).
KNOT_PERIODS = 10
#: OSQP tolerances, then polishing: the bounds' third decimal is the problem's (1e-8 gives
#: the same to 1e-5 m/s², five times slower).
_TOLERANCE = 1e-6
_MAX_ITERATIONS = 400_000


class BoundError(RuntimeError):
    """The QP did not solve: no bound can be claimed."""


@dataclass(frozen=True)
class TiltEnvelope:
    """The relaxed limits on the tilt's force F = −g·sin θ (see the module docstring)."""

    force_limit_mps2: float  #: g·sin α
    force_rate_limit_mps3: float  #: g·θ̇_max
    force_acceleration_limit_mps4: float  #: g·(θ̈_max + sin α·θ̇_max²)
    output_period_s: float  #: the cueing's output period (the evaluator's grid)

    @property
    def knot_period_s(self) -> float:
        """Spacing of the force plan's knots, s."""
        return KNOT_PERIODS * self.output_period_s

    @classmethod
    def from_config(cls, config: CueingConfig, tilt_limit_rad: float) -> TiltEnvelope:
        """Relax ``config``'s tilt limits, within ±``tilt_limit_rad``, to bounds on F."""
        g = STANDARD_GRAVITY
        rate, acceleration = config.tilt_rate_limit, config.tilt_acceleration_limit
        sin_alpha = math.sin(tilt_limit_rad)
        return cls(
            force_limit_mps2=g * sin_alpha,
            force_rate_limit_mps3=g * rate,
            force_acceleration_limit_mps4=g * (acceleration + sin_alpha * rate * rate),
            output_period_s=config.dt,
        )

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> TiltEnvelope:
        """Relax a parameters file's ``cueing.*`` tilt limits and ``limits.tilt``."""
        config = CueingConfig.from_parameters(params)
        return cls.from_config(config, float(params['limits.tilt']))


@dataclass(frozen=True)
class Bound:
    """One motion's least error: ``rms_error`` (m/s²) and the plan behind it."""

    motion: str
    rms_error: float
    time_s: FloatArray  #: the knots
    force_mps2: FloatArray  #: F at the knots
    perceived_vehicle_mps2: FloatArray  #: the target, at the knots


def _vehicle_on_output_grid(motion: VehicleMotion, envelope: TiltEnvelope) -> FloatArray:
    """Hold the vehicle's specific force (N, 3; m/s²) on the output grid, as the cueing does."""
    dt = envelope.output_period_s
    grid = np.arange(round(motion.duration / dt) + 1, dtype=np.float64) * dt
    force, _ = vehicle_on_grid(motion, grid)
    return np.asarray(force, dtype=np.float64)


def perceived_vehicle(motion: VehicleMotion, envelope: TiltEnvelope) -> FloatArray:
    """Return the perceived vehicle f_x (m/s²) at the knots, as the evaluator computes it."""
    held = _vehicle_on_output_grid(motion, envelope)
    perceived = perceived_specific_force(held, envelope.output_period_s)[:, 0]
    return np.asarray(perceived[::KNOT_PERIODS], dtype=np.float64)


def onset_index(motion: VehicleMotion, envelope: TiltEnvelope, threshold: float = 1e-6) -> int:
    """Last knot at or before the moment the motion's f_x first leaves zero.

    (|f_x| > ``threshold`` m/s².) A controller that cannot know when the motion starts
    has, up to that moment, the plan of a vehicle that stays still: at rest. Raises
    ``ValueError`` for a motion that never starts, or is moving at its first sample.
    """
    fx = _vehicle_on_output_grid(motion, envelope)[:, 0]
    moving = np.flatnonzero(np.abs(fx) > threshold)
    if len(moving) == 0 or moving[0] == 0:
        raise ValueError(f'{motion.name}: no onset (f_x never or always non-zero)')
    return int(moving[0]) // KNOT_PERIODS


def _common_knots(a: VehicleMotion, b: VehicleMotion, envelope: TiltEnvelope) -> int:
    """Count the leading knots up to the moment the two motions' inputs first differ."""
    fa, fb = _vehicle_on_output_grid(a, envelope), _vehicle_on_output_grid(b, envelope)
    m = min(len(fa), len(fb))
    differ = np.flatnonzero(np.any(np.abs(fa[:m] - fb[:m]) > 1e-12, axis=1))
    if len(differ) == 0:
        return (m - 1) // KNOT_PERIODS + 1
    return int(differ[0]) // KNOT_PERIODS + 1


def _otolith_foh(period: float) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    tf = OTOLITH.transfer_function()
    a, b, c, d, _ = signal.cont2discrete(
        signal.tf2ss(tf.numerator, tf.denominator), period, method='foh'
    )
    return np.asarray(a), np.asarray(b)[:, 0], np.asarray(c)[0], float(np.asarray(d)[0, 0])


def model_error(force: FloatArray, target: FloatArray, envelope: TiltEnvelope) -> FloatArray:
    """Perceived error (m/s²) at the knots of a force ``force`` linear between knots."""
    a, b, c, d = _otolith_foh(envelope.knot_period_s)
    x = np.zeros(len(b))
    out = np.empty(len(force))
    for k, u in enumerate(force):
        out[k] = c @ x + d * u - target[k]
        x = a @ x + b * u
    return out


def _rms(error: FloatArray) -> float:
    return float(np.sqrt(np.mean(error * error)))


def least_causal_error(
    motions: Sequence[VehicleMotion],
    envelope: TiltEnvelope,
    hidden_until: Sequence[int | None] | None = None,
    tied: bool = True,
) -> list[Bound]:
    """Least mean-square perceived f_x error over ``motions``, each plan its own or tied.

    ``tied``: the plans of motions whose inputs agree up to knot k are equal up to k
    (the motions are compared pairwise in the order given: put them so that each agrees
    with the next for longest, e.g. steps by length). ``hidden_until[i]``: motion i's
    plan stays at rest up to that knot (None: free). Minimises the sum of the motions'
    mean-square errors; returns each motion's RMS error and plan.
    """
    if not motions:
        raise ValueError('no motions')
    hidden = list(hidden_until) if hidden_until is not None else [None] * len(motions)
    targets = [perceived_vehicle(m, envelope) for m in motions]
    lengths = [len(t) for t in targets]
    n = max(lengths)
    a, b, c, d = _otolith_foh(envelope.knot_period_s)
    nx = len(b)
    # variables per motion: F (n), otolith state x (nx·n), error e (n)
    per = n + nx * n + n
    total = per * len(motions)
    p_diag = np.zeros(total)
    rows: list[sparse.spmatrix] = []
    lower: list[FloatArray] = []
    upper: list[FloatArray] = []

    def constrain(block: sparse.spmatrix, lo: Any, hi: Any) -> None:
        rows.append(sparse.csr_matrix(block))
        lower.append(np.broadcast_to(np.asarray(lo, dtype=np.float64), block.shape[0]).copy())
        upper.append(np.broadcast_to(np.asarray(hi, dtype=np.float64), block.shape[0]).copy())

    def placed(i: int, offset: int, block: sparse.spmatrix) -> sparse.spmatrix:
        """``block`` acting on motion i's variables from ``offset`` on."""
        left = sparse.csr_matrix((block.shape[0], i * per + offset))
        right = sparse.csr_matrix((block.shape[0], total - i * per - offset - block.shape[1]))
        return sparse.hstack([left, block, right])

    shift = sparse.eye(n, n, -1, format='csr')
    dynamics = sparse.eye(n * nx) - sparse.kron(shift, sparse.csr_matrix(a))
    drive = -sparse.kron(shift, sparse.csr_matrix(b[:, None]))
    output = -sparse.kron(sparse.eye(n), sparse.csr_matrix(c[None, :]))
    first = sparse.diags([-1.0, 1.0], [0, 1], shape=(n - 1, n))
    second = sparse.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n))
    h = envelope.knot_period_s
    for i, (target, length) in enumerate(zip(targets, lengths, strict=True)):
        padded = np.concatenate([target, np.full(n - length, target[-1])])
        weight = (np.arange(n) < length).astype(np.float64) / length
        p_diag[i * per + n + nx * n : (i + 1) * per] = 2.0 * weight
        # x_{k+1} = A·x_k + B·F_k, x_0 = 0 (the operator adapted to sitting still)
        constrain(placed(i, 0, sparse.hstack([drive, dynamics])), 0.0, 0.0)
        # e_k = C·x_k + D·F_k − target_k
        block = sparse.hstack([-d * sparse.eye(n), output, sparse.eye(n)])
        constrain(placed(i, 0, block), -padded, -padded)
        limit = envelope.force_limit_mps2
        constrain(placed(i, 0, sparse.eye(n)), -limit, limit)
        rate = envelope.force_rate_limit_mps3 * h
        constrain(placed(i, 0, first), -rate, rate)
        accel = envelope.force_acceleration_limit_mps4 * h * h
        constrain(placed(i, 0, second), -accel, accel)
        last_hidden = hidden[i]
        rest = 0 if last_hidden is None else last_hidden + 1  # F_0 = 0 always: at rest
        constrain(placed(i, 0, sparse.eye(max(rest, 1), n)), 0.0, 0.0)
    if tied:
        for i in range(len(motions) - 1):
            common = _common_knots(motions[i], motions[i + 1], envelope)
            if common:
                tie = sparse.eye(common, n)
                block = sparse.hstack(
                    [
                        sparse.csr_matrix((common, i * per)),
                        tie,
                        sparse.csr_matrix((common, per - n)),
                        -tie,
                        sparse.csr_matrix((common, total - (i + 1) * per - n)),
                    ]
                )
                constrain(block, 0.0, 0.0)
    problem = osqp.OSQP()
    problem.setup(
        sparse.diags(p_diag).tocsc(),
        np.zeros(total),
        sparse.vstack(rows).tocsc(),
        np.concatenate(lower),
        np.concatenate(upper),
        verbose=False,
        eps_abs=_TOLERANCE,
        eps_rel=_TOLERANCE,
        max_iter=_MAX_ITERATIONS,
        polishing=True,
    )
    result = problem.solve(raise_error=False)  # a failure is reported below, with its status
    if result.info.status != 'solved':
        raise BoundError(f'OSQP: {result.info.status}')
    bounds = []
    for i, (motion, target, length) in enumerate(zip(motions, targets, lengths, strict=True)):
        force = np.asarray(result.x[i * per : i * per + length], dtype=np.float64)
        start = i * per + n + nx * n
        error = np.asarray(result.x[start : start + length], dtype=np.float64)
        knots = np.arange(length, dtype=np.float64) * h
        bounds.append(Bound(motion.name, _rms(error), knots, force, target))
    return bounds


def least_error(
    motion: VehicleMotion, envelope: TiltEnvelope, hidden_until: int | None = None
) -> Bound:
    """Least perceived f_x RMS error (m/s²) on one motion, plan at rest up to ``hidden_until``."""
    return least_causal_error([motion], envelope, [hidden_until], tied=False)[0]


#: Families of motions that agree until they end: the step of :func:`step` held this long
#: (s), and :func:`braking_stop` from these speeds (m/s) at its 3.5 m/s².
STEP_HOLDS_S = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 16.0)
BRAKING_SPEEDS_MPS = (4.0, 8.0, 12.0, 16.0, 20.0, 24.0)


def families() -> dict[str, list[tuple[str, VehicleMotion]]]:
    """Return the families of :data:`STEP_HOLDS_S` and :data:`BRAKING_SPEEDS_MPS`, labelled.

    Within a family the inputs agree until the shorter one ends (a braking from a
    higher speed lasts longer), and each member agrees longest with the next.
    """
    return {
        'step': [(f'step held {h:g} s', step(hold=h)) for h in STEP_HOLDS_S],
        'braking': [
            (f'braking from {v:g} m/s', braking_stop(speed=v)) for v in BRAKING_SPEEDS_MPS
        ],
    }


def has_onset(motion: VehicleMotion, envelope: TiltEnvelope) -> bool:
    """Whether the motion starts from rest and then moves in f_x (see :func:`onset_index`)."""
    try:
        onset_index(motion, envelope)
    except ValueError:
        return False
    return True


def motion_bounds(motion: VehicleMotion, envelope: TiltEnvelope) -> dict[str, float | None]:
    """``clairvoyant`` and, where the motion has an onset, ``onset_hidden`` RMS errors (m/s²)."""
    clairvoyant = least_error(motion, envelope).rms_error
    hidden = None
    if has_onset(motion, envelope):
        hidden = least_error(motion, envelope, onset_index(motion, envelope)).rms_error
    return {'clairvoyant': clairvoyant, 'onset_hidden': hidden}


def family_bounds(
    members: Sequence[VehicleMotion], envelope: TiltEnvelope
) -> list[dict[str, float | None]]:
    """Per member: ``causal`` (the family's tied optimum), ``onset_hidden``, ``clairvoyant``."""
    hidden = [onset_index(m, envelope) for m in members]
    causal = least_causal_error(members, envelope, hidden)
    return [
        {'causal': c.rms_error, **motion_bounds(m, envelope)}
        for c, m in zip(causal, members, strict=True)
    ]

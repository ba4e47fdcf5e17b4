"""Continuous filters of the motion cueing and their exact discretisation.

A filter is specified in continuous time, as the washout literature gives it
(Reid & Nahon 1985; Nahon & Reid 1990): a kind (``lowpass`` or ``highpass``), an order
(1 or 2), a natural frequency ω (rad/s), a damping ratio ζ (order 2) and a gain k:

* low-pass,  order 1: k·ω / (s + ω);        order 2: k·ω² / (s² + 2ζω·s + ω²)
* high-pass, order 1: k·s / (s + ω);        order 2: k·s² / (s² + 2ζω·s + ω²)
* ``integrate=True`` (high-pass only) divides by s: the washout of a rate (rad/s) that
  outputs the angle (rad), e.g. k·s / (s² + 2ζω·s + ω²).

:meth:`TransferFunction.discretise` turns any proper transfer function into a discrete
state-space system at the output period ``dt`` (s), by zero-order hold (exact for an
input held over each period: the discrete state equals the continuous state at every
sample) or by Tustin's bilinear map with prewarping (exact frequency response at the
prewarp frequency). The result steps with plain Python floats (two states at most for
the cueing filters, a handful of multiplications per sample) and gives, besides the
output y, its time derivative ẏ (the second output row C·A, C·B of the continuous
system), which the cueing feeds forward to its limiters.

>>> f = FilterSpec('lowpass', 2, natural_frequency=2.0, damping=1.0, gain=0.6)
>>> stepper = f.transfer_function().discretise(0.004).stepper()
>>> for _ in range(5000):
...     y, rate = stepper.step(2.0)
>>> round(y, 9), round(rate, 9)
(1.2, 0.0)
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
FilterKind = Literal['lowpass', 'highpass']
Discretisation = Literal['zoh', 'tustin']

#: Discretisation methods: name -> description.
DISCRETISATIONS = {
    'zoh': 'zero-order hold: exact for an input held over each output period',
    'tustin': 'bilinear (Tustin) map, prewarped at the natural frequency',
}


class FilterError(ValueError):
    """A filter specification that is not a stable, proper, finite filter."""


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise FilterError(f'{name} must be positive and finite, got {value!r}')
    return value


@dataclass(frozen=True)
class TransferFunction:
    """A continuous transfer function num(s)/den(s), coefficients in descending powers.

    >>> tf = TransferFunction((1.0,), (1.0, 1.0))  # 1/(s + 1)
    >>> tf.dc_gain
    1.0
    """

    numerator: tuple[float, ...]
    denominator: tuple[float, ...]

    def __post_init__(self) -> None:
        num = np.trim_zeros(np.asarray(self.numerator, dtype=np.float64), 'f')
        den = np.trim_zeros(np.asarray(self.denominator, dtype=np.float64), 'f')
        if den.size == 0 or not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise FilterError('a transfer function needs finite coefficients and a denominator')
        if num.size > den.size:
            raise FilterError('the transfer function is improper (numerator of higher degree)')
        if den.size > 1 and np.any(np.roots(den).real >= 0.0):
            raise FilterError(f'unstable or marginally stable poles: {np.roots(den)}')

    @property
    def dc_gain(self) -> float:
        """Gain at s = 0 (the response to a constant input)."""
        return float(self.numerator[-1] / self.denominator[-1]) if self.numerator else 0.0

    def frequency_response(self, w: ArrayLike) -> NDArray[np.complex128]:
        """Continuous frequency response H(jω) at ``w`` (rad/s), via ``scipy.signal.freqs``."""
        _, h = signal.freqs(self.numerator, self.denominator, worN=np.asarray(w, dtype=float))
        return np.asarray(h, dtype=np.complex128)

    def discretise(
        self, dt: float, method: Discretisation = 'zoh', prewarp: float | None = None
    ) -> DiscreteFilter:
        """Return the discrete state-space filter at period ``dt`` (s).

        ``method='zoh'`` is exact for a sample-and-hold input; ``'tustin'`` prewarps at
        ``prewarp`` (rad/s, default: no prewarp) so that the discrete response equals the
        continuous one at that frequency. Both outputs (y and ẏ) are discretised together.
        """
        dt = _positive('dt', dt)
        if method not in DISCRETISATIONS:
            known = ', '.join(DISCRETISATIONS)
            raise FilterError(f'unknown discretisation {method!r}; use one of {known}')
        with warnings.catch_warnings():  # a zero gain's all-zero numerator is fine here
            warnings.simplefilter('ignore', signal.BadCoefficients)
            a, b, c, d = signal.tf2ss(self.numerator, self.denominator)
        n = a.shape[0]
        if n == 0:  # a pure gain
            a, b, c = np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1))
        # Second output: the derivative ẏ = C·A·x + C·B·u (+ D·u̇, not representable: the
        # input is held, so u̇ is zero between samples and impulsive at them).
        c2 = np.vstack([c, c @ a])
        d2 = np.vstack([d, c @ b])
        if method == 'zoh':
            ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c2, d2), dt, method='zoh')
        else:
            # Tustin prewarped at ω0 is the plain bilinear map at a stretched period.
            period = dt
            if prewarp is not None:
                w0 = _positive('prewarp', prewarp)
                if w0 * dt / 2.0 >= math.pi / 2.0:
                    raise FilterError('the prewarp frequency must lie below Nyquist')
                period = 2.0 * math.tan(w0 * dt / 2.0) / w0
            ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c2, d2), period, method='bilinear')
        return DiscreteFilter(
            np.asarray(ad, dtype=float),
            np.asarray(bd, dtype=float).reshape(-1),
            np.asarray(cd, dtype=float),
            np.asarray(dd, dtype=float).reshape(-1),
            dt,
            self,
        )

    def filter_series(self, u: ArrayLike, dt: float, method: Discretisation = 'zoh') -> FloatArray:
        """Filter a whole sampled series ``u`` (period ``dt`` s, held) from rest; vectorised."""
        b, a = self.discretise(dt, method).coefficients()
        return np.asarray(signal.lfilter(b, a, np.asarray(u, dtype=float)), dtype=np.float64)


@dataclass(frozen=True)
class FilterSpec:
    """A cueing filter in the washout literature's terms (see the module docstring).

    ``natural_frequency`` ω in rad/s, ``damping`` ζ (dimensionless, order 2 only),
    ``gain`` k in output units per input unit.

    >>> FilterSpec('highpass', 1, 1.0).transfer_function()
    TransferFunction(numerator=(1.0, 0.0), denominator=(1.0, 1.0))
    """

    kind: FilterKind
    order: int
    natural_frequency: float
    damping: float = 1.0
    gain: float = 1.0
    integrate: bool = False

    def __post_init__(self) -> None:
        if self.kind not in ('lowpass', 'highpass'):
            raise FilterError(f"kind must be 'lowpass' or 'highpass', got {self.kind!r}")
        if self.order not in (1, 2):
            raise FilterError(f'order must be 1 or 2, got {self.order!r}')
        _positive('natural_frequency (rad/s)', self.natural_frequency)
        _positive('damping', self.damping)
        if not math.isfinite(self.gain):
            raise FilterError(f'gain must be finite, got {self.gain!r}')
        if self.integrate and self.kind != 'highpass':
            raise FilterError('only a high-pass can be integrated (a low-pass would drift)')

    def transfer_function(self) -> TransferFunction:
        """Return the continuous transfer function of this specification."""
        w, z, k = float(self.natural_frequency), float(self.damping), float(self.gain)
        den = (1.0, w) if self.order == 1 else (1.0, 2.0 * z * w, w * w)
        if self.kind == 'lowpass':
            num: tuple[float, ...] = (k * w,) if self.order == 1 else (k * w * w,)
        else:
            num = (k, 0.0) if self.order == 1 else (k, 0.0, 0.0)
        if self.integrate:
            num = num[:-1]  # divide by s: drop the trailing zero of the high-pass numerator
        return TransferFunction(num, den)

    @classmethod
    def from_parameters(
        cls, params: Mapping[str, Any], prefix: str, kind: FilterKind, integrate: bool = False
    ) -> FilterSpec:
        """Build from flat ``<prefix>.order``, ``.frequency``, ``.damping``, ``.gain``."""
        try:
            return cls(
                kind,
                int(params[f'{prefix}.order']),
                float(params[f'{prefix}.frequency']),
                float(params[f'{prefix}.damping']),
                float(params[f'{prefix}.gain']),
                integrate,
            )
        except KeyError as exc:
            raise FilterError(f'missing parameter {exc.args[0]}') from exc
        except (TypeError, ValueError) as exc:
            if isinstance(exc, FilterError):
                raise FilterError(f'{prefix}: {exc}') from exc
            raise FilterError(f'{prefix}: not a number: {exc}') from exc


@dataclass(frozen=True)
class DiscreteFilter:
    """A discrete state-space filter x⁺ = A·x + B·u with outputs [y, ẏ] = C·x + D·u."""

    a: FloatArray
    b: FloatArray
    c: FloatArray
    d: FloatArray
    dt: float
    continuous: TransferFunction

    def frequency_response(self, w: ArrayLike) -> NDArray[np.complex128]:
        """Discrete response of the y output at ``w`` (rad/s): C·(zI - A)⁻¹·B + D, z = e^(jωT)."""
        z = np.exp(1j * np.asarray(w, dtype=float).reshape(-1) * self.dt)
        eye = np.eye(self.a.shape[0])
        h = [self.c[0] @ np.linalg.solve(zk * eye - self.a, self.b) + self.d[0] for zk in z]
        return np.asarray(h, dtype=np.complex128)

    def coefficients(self) -> tuple[FloatArray, FloatArray]:
        """(b, a) of the y output's discrete transfer function in z⁻¹, for ``lfilter``."""
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', signal.BadCoefficients)
            num, den = signal.ss2tf(self.a, self.b.reshape(-1, 1), self.c[:1], self.d[:1])
        return np.asarray(num[0], dtype=float), np.asarray(den, dtype=float)

    def equilibrium_state(self, u: float) -> FloatArray:
        """State x with x = A·x + B·u: where a constant input ``u`` leaves the filter."""
        n = self.a.shape[0]
        return np.asarray(np.linalg.solve(np.eye(n) - self.a, self.b * u), dtype=np.float64)

    def stepper(self) -> FilterStepper:
        """Return a fresh per-sample stepper of this filter, at rest."""
        return FilterStepper(self)


class FilterStepper:
    """Steps a :class:`DiscreteFilter` of up to two states with plain Python floats.

    ``step(u)`` returns (y, ẏ) at the current sample and advances the state one period.
    """

    __slots__ = (
        '_a00',
        '_a01',
        '_a10',
        '_a11',
        '_b0',
        '_b1',
        '_c00',
        '_c01',
        '_c10',
        '_c11',
        '_d0',
        '_d1',
        '_x0',
        '_x1',
        'filter',
    )

    def __init__(self, discrete: DiscreteFilter) -> None:
        n = discrete.a.shape[0]
        if n > 2:
            raise FilterError(f'FilterStepper handles at most 2 states, got {n}')
        a = np.zeros((2, 2))
        b = np.zeros(2)
        c = np.zeros((2, 2))
        a[:n, :n], b[:n], c[:, :n] = discrete.a, discrete.b, discrete.c
        self.filter = discrete
        self._a00, self._a01, self._a10, self._a11 = (float(v) for v in a.ravel())
        self._b0, self._b1 = float(b[0]), float(b[1])
        self._c00, self._c01, self._c10, self._c11 = (float(v) for v in c.ravel())
        self._d0, self._d1 = float(discrete.d[0]), float(discrete.d[1])
        self._x0 = self._x1 = 0.0

    def step(self, u: float) -> tuple[float, float]:
        """Output (y, ẏ) for input ``u`` at this sample, then advance one period."""
        x0, x1 = self._x0, self._x1
        y = self._c00 * x0 + self._c01 * x1 + self._d0 * u
        rate = self._c10 * x0 + self._c11 * x1 + self._d1 * u
        self._x0 = self._a00 * x0 + self._a01 * x1 + self._b0 * u
        self._x1 = self._a10 * x0 + self._a11 * x1 + self._b1 * u
        return y, rate

    def output(self, u: float) -> tuple[float, float]:
        """(y, ẏ) that ``step(u)`` would return, without advancing."""
        return (
            self._c00 * self._x0 + self._c01 * self._x1 + self._d0 * u,
            self._c10 * self._x0 + self._c11 * self._x1 + self._d1 * u,
        )

    def reset(self) -> None:
        """Back to rest (zero state)."""
        self._x0 = self._x1 = 0.0

    def reset_to_equilibrium(self, u: float) -> None:
        """Put the state where a constant input ``u`` leaves it (a high-pass then outputs 0)."""
        x = self.filter.equilibrium_state(u)
        self._x0 = float(x[0])
        self._x1 = float(x[1]) if x.size > 1 else 0.0

    def reset_to_output(self, y: float) -> None:
        """Equilibrium state whose output is ``y`` (needs a non-zero DC gain: a low-pass)."""
        gain = self.filter.continuous.dc_gain
        if gain == 0.0:
            raise FilterError('reset_to_output needs a filter with a non-zero DC gain')
        self.reset_to_equilibrium(y / gain)

    @property
    def state(self) -> tuple[float, float]:
        """The current state (x0, x1)."""
        return self._x0, self._x1

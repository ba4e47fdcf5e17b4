"""Benchmark: closed-form kinematics against a naive per-sample scipy.optimize solve.

Forward (crank -> tilt) and inverse (tilt -> crank) kinematics of the shipped geometry,
per call for scalars and per element for arrays, each against a naive reference measured
in the same run: ``scipy.optimize.fsolve`` on the two loop-closure equations, one sample at
a time from the neutral pose. Reported as ratios (naive time / closed-form time), which is
what stays comparable between machines; absolute times are printed for context only.

Run::

    .venv/bin/python bench/bench_kinematics.py              # 10^6 elements
    .venv/bin/python bench/bench_kinematics.py --size 100000 --json runs/bench/kinematics.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy import optimize

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.kinematics import LinkageGeometry, PlatformKinematics


def shipped_kinematics() -> PlatformKinematics:
    return PlatformKinematics(LinkageGeometry.from_parameters(load_parameters()))


def _loop(kin: PlatformKinematics, phi1: float, phi2: float, phi3: float) -> np.ndarray:
    """Loop residual (m): l1·e(φ1) + l2·e(φ2) - l3·e(φ3) - (D - A)."""
    g = kin.geometry
    gap = kin.pivot_d - kin.pivot_a
    return np.array(
        [
            g.input_crank * math.cos(phi1)
            + g.coupler * math.cos(phi2)
            - g.output_crank * math.cos(phi3)
            - gap[0],
            g.input_crank * math.sin(phi1)
            + g.coupler * math.sin(phi2)
            - g.output_crank * math.sin(phi3)
            - gap[1],
        ]
    )


def naive_forward(kin: PlatformKinematics, crank: np.ndarray) -> np.ndarray:
    """Tilt (rad) per crank angle (rad) by fsolve on the loop, from the neutral pose each time."""
    neutral = kin.forward(0.0)
    guess = np.array([float(neutral.phi2), float(neutral.phi3)])
    tilt = np.empty(len(crank))
    for k, c in enumerate(crank):
        phi1 = kin.phi1_neutral + float(c)
        solution, _, ier, message = optimize.fsolve(
            lambda x, p=phi1: _loop(kin, p, x[0], x[1]), guess, full_output=True, xtol=1e-13
        )
        if ier != 1:
            raise RuntimeError(f'fsolve did not converge at crank {c}: {message}')
        tilt[k] = -math.remainder(solution[0], 2.0 * math.pi)
    return tilt


def naive_inverse(kin: PlatformKinematics, tilt: np.ndarray) -> np.ndarray:
    """Crank angle (rad) per tilt (rad) by fsolve on the loop with φ2 = -θ fixed."""
    neutral = kin.forward(0.0)
    guess = np.array([kin.phi1_neutral, float(neutral.phi3)])
    crank = np.empty(len(tilt))
    for k, t in enumerate(tilt):
        solution, _, ier, message = optimize.fsolve(
            lambda x, p=-float(t): _loop(kin, x[0], p, x[1]), guess, full_output=True, xtol=1e-13
        )
        if ier != 1:
            raise RuntimeError(f'fsolve did not converge at tilt {t}: {message}')
        crank[k] = math.remainder(solution[0] - kin.phi1_neutral, 2.0 * math.pi)
    return crank


def seconds_per_item(work: Callable[[], object], items: int, repeats: int = 3) -> float:
    """Best of ``repeats`` wall-clock times of ``work()``, divided by ``items`` (s)."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - start)
    return best / items


def run(
    size: int = 1_000_000, scalar_calls: int = 2000, naive_samples: int = 300, repeats: int = 3
) -> dict:
    """Measure everything; returns seconds per item and the naive / closed-form ratios."""
    kin = shipped_kinematics()
    lo, hi = kin.crank_limits(math.radians(20.0))  # the working range
    rng = np.random.default_rng(0)
    crank_array = rng.uniform(lo, hi, size)
    tilt_array = kin.tilt(crank_array)
    crank_scalars = [float(c) for c in crank_array[:scalar_calls]]
    tilt_scalars = [float(t) for t in tilt_array[:scalar_calls]]
    crank_naive, tilt_naive = crank_array[:naive_samples], tilt_array[:naive_samples]

    def scalar_forward() -> None:
        for c in crank_scalars:
            kin.tilt(c)

    def scalar_inverse() -> None:
        for t in tilt_scalars:
            kin.crank_from_tilt(t)

    timings = {
        'forward_scalar_s': seconds_per_item(scalar_forward, len(crank_scalars), repeats),
        'inverse_scalar_s': seconds_per_item(scalar_inverse, len(tilt_scalars), repeats),
        'forward_array_s': seconds_per_item(lambda: kin.tilt(crank_array), size, repeats),
        'inverse_array_s': seconds_per_item(
            lambda: kin.crank_from_tilt(tilt_array), size, repeats
        ),
        'forward_naive_s': seconds_per_item(
            lambda: naive_forward(kin, crank_naive), naive_samples, 1
        ),
        'inverse_naive_s': seconds_per_item(
            lambda: naive_inverse(kin, tilt_naive), naive_samples, 1
        ),
    }
    agreement = {
        'forward_max_abs_rad': float(
            np.max(np.abs(naive_forward(kin, crank_naive) - tilt_array[:naive_samples]))
        ),
        'inverse_max_abs_rad': float(
            np.max(np.abs(naive_inverse(kin, tilt_naive) - crank_array[:naive_samples]))
        ),
    }
    ratios = {
        f'{way}_{kind}': timings[f'{way}_naive_s'] / timings[f'{way}_{kind}_s']
        for way in ('forward', 'inverse')
        for kind in ('scalar', 'array')
    }
    return {
        'size': size,
        'scalar_calls': len(crank_scalars),
        'naive_samples': naive_samples,
        'seconds_per_item': timings,
        'speedup_vs_naive': ratios,
        'agreement': agreement,
    }


def table(results: dict) -> str:
    """Return the results as a text table."""
    t, r = results['seconds_per_item'], results['speedup_vs_naive']
    rows = [
        f'kinematics benchmark (shipped geometry; naive = fsolve per sample, '
        f'{results["naive_samples"]} samples)',
        f'{"case":32s} {"µs per item":>12s} {"naive / this":>13s}',
    ]
    for way in ('forward', 'inverse'):
        rows.append(f'{way + " naive (fsolve)":32s} {t[f"{way}_naive_s"] * 1e6:12.3f} {1.0:13.1f}')
        rows.append(
            f'{way + " scalar call":32s} {t[f"{way}_scalar_s"] * 1e6:12.3f} '
            f'{r[f"{way}_scalar"]:13.1f}'
        )
        rows.append(
            f'{way + " array, per element":32s} {t[f"{way}_array_s"] * 1e6:12.4f} '
            f'{r[f"{way}_array"]:13.0f}'
        )
    a = results['agreement']
    rows.append(
        f'naive vs closed form: forward {a["forward_max_abs_rad"]:.1e} rad, '
        f'inverse {a["inverse_max_abs_rad"]:.1e} rad'
    )
    rows.append(f'(arrays of {results["size"]} elements, {results["scalar_calls"]} scalar calls)')
    return '\n'.join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--size', type=int, default=1_000_000, help='array length (10^6)')
    parser.add_argument('--scalar-calls', type=int, default=2000)
    parser.add_argument('--naive-samples', type=int, default=300)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--json', type=Path, default=None, help='also write the results here')
    args = parser.parse_args(argv)
    results = run(args.size, args.scalar_calls, args.naive_samples, args.repeats)
    print(table(results))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())

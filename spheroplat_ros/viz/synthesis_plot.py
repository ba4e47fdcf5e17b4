"""The synthesis plot: a four-bar design, its head centre, and the Pareto front.

It shows what ``spheroplat synth --plot`` found.

Three panels: the linkage in its plane (m, origin at the rod centre at neutral) at both
tilt limits and at neutral, like the seed's Fig. 3, with the rod centre's and the head
centre's paths, the head sphere and the envelope; a zoom on the head centre's path (mm
about its neutral point, coloured by tilt) inside the sphere; and the Pareto front of
envelope area against worst head deviation of each assembly, the chosen design starred.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from spheroplat_ros.core.motion.kinematics import PlatformKinematics
from spheroplat_ros.core.motion.synthesis import ASSEMBLY_TEXT, SynthesisResult

logger = logging.getLogger(__name__)


def _linkage_lines(kin: PlatformKinematics, crank: float) -> list[tuple[Any, Any]]:
    pose = kin.forward(crank)
    return [
        (kin.pivot_a, pose.joint_b),
        (pose.joint_b, pose.joint_c),
        (kin.pivot_d, pose.joint_c),
        (kin.pivot_a, kin.pivot_d),
        (pose.rod_centre, pose.head),
    ]


def plot_synthesis(result: SynthesisResult, path: str | Path) -> Path:
    """Draw the design like the seed's Fig. 3, a zoom on the head, and the Pareto front."""
    design, req = result.design, result.requirements
    kin = PlatformKinematics(design.geometry)
    h, r, alpha = req.head_height, req.head_radius, req.tilt_limit
    tilt = np.linspace(-alpha, alpha, 401)
    pose = kin.forward(kin.crank_from_tilt(tilt))
    fig = Figure(figsize=(17, 6.5))
    FigureCanvasAgg(fig)
    ax_link, ax_head, ax_front = fig.subplots(
        1, 3, gridspec_kw={'width_ratios': [1.25, 1.0, 1.15]}
    )

    styles = [
        (-alpha, '#1f77b4', f'-{math.degrees(alpha):.0f}°', '--'),
        (0.0, 'black', 'neutral', '-'),
        (alpha, '#d62728', f'+{math.degrees(alpha):.0f}°', '--'),
    ]
    for angle, colour, label, dash in styles:
        crank = float(kin.crank_from_tilt(angle))
        for k, (p, q) in enumerate(_linkage_lines(kin, crank)):
            ax_link.plot(
                [p[0], q[0]],
                [p[1], q[1]],
                dash,
                color=colour,
                lw=1.0 if k == 4 else 2.2,
                alpha=0.8 if k == 4 else 1.0,
                label=label if k == 0 else None,
            )
        joints = kin.forward(crank)
        ax_link.plot(*np.stack([joints.joint_b, joints.joint_c]).T, 'o', color=colour, ms=5)
    ax_link.plot(
        *np.stack([kin.pivot_a, kin.pivot_d]).T,
        's',
        color='black',
        ms=8,
        label='ground pivots A, D',
    )
    ax_link.plot(
        pose.rod_centre[:, 0],
        pose.rod_centre[:, 1],
        color='#2ca02c',
        lw=2.5,
        label='rod centre S trajectory',
    )
    ax_link.plot(
        pose.head[:, 0],
        pose.head[:, 1],
        color='#9467bd',
        lw=2.5,
        label='head centre H trajectory (zoom: middle)',
    )
    ax_link.add_patch(Circle((0.0, h), r, fill=False, color='#ff7f0e', lw=1.5))
    cranks = kin.crank_from_tilt(tilt)
    swept = kin.forward(cranks)
    corners = np.concatenate([swept.joint_b, swept.joint_c, kin.pivot_a[None], kin.pivot_d[None]])
    low, high = corners.min(axis=0), corners.max(axis=0)
    ax_link.add_patch(
        Rectangle(
            tuple(low),
            *(high - low),
            fill=False,
            ls=':',
            color='grey',
            lw=1.2,
            label=f'envelope {design.envelope_width:.3f} x {design.envelope_height:.3f} m',
        )
    )
    ax_link.set_aspect('equal')
    ax_link.grid(alpha=0.3)
    ax_link.set_xlabel('x, m (forward)')
    ax_link.set_ylabel('y, m (up); origin: rod centre at neutral')
    ax_link.set_title(
        f'{design.geometry.assembly} assembly: l0={kin.geometry.ground_link:.3f}, '
        f'l1=l3={kin.geometry.input_crank:.3f}, l2={kin.geometry.coupler:.3f} m'
    )
    ax_link.legend(loc='upper center', bbox_to_anchor=(0.5, -0.11), fontsize=8, ncol=3)
    ax_link.set_ylim(float(low[1]) - 0.1, max(h, float(high[1])) + 0.1)

    # zoom on the head: millimetres about its neutral point
    offset_mm = (pose.head - np.array([0.0, h])) * 1e3
    circle = np.linspace(0.0, 2.0 * math.pi, 361)
    ax_head.plot(
        r * 1e3 * np.cos(circle),
        r * 1e3 * np.sin(circle),
        color='#ff7f0e',
        lw=1.5,
        label=f'r = {r * 1e3:.0f} mm sphere',
    )
    points = ax_head.scatter(
        offset_mm[:, 0], offset_mm[:, 1], c=np.degrees(tilt), s=6, cmap='coolwarm', zorder=3
    )
    fig.colorbar(points, ax=ax_head, label='tilt θ, °', shrink=0.8)
    worst = int(np.argmax(np.hypot(offset_mm[:, 0], offset_mm[:, 1])))
    ax_head.plot(
        *offset_mm[worst], 'k*', ms=10, label=f'worst {design.head_deviation * 1e3:.3f} mm'
    )
    ax_head.plot(0.0, 0.0, 'k+', ms=12, label='neutral head centre')
    ax_head.set_aspect('equal')
    lim = 1.25 * r * 1e3
    ax_head.set_xlim(-lim, lim)
    ax_head.set_ylim(-lim, lim)
    ax_head.grid(alpha=0.3)
    ax_head.set_xlabel('head x offset, mm')
    ax_head.set_ylabel('head y offset, mm')
    ax_head.set_title(f'head centre over ±{math.degrees(alpha):.0f}° tilt')
    ax_head.legend(loc='lower center', fontsize=8)

    colours = {'above': '#8c564b', 'below': '#17becf'}
    for assembly, front in result.pareto.items():
        if not front:
            continue
        dev = np.array([d.head_deviation for d in front]) * 1e3
        area = np.array([d.envelope_area for d in front])
        ax_front.plot(
            dev,
            area,
            'o-',
            color=colours.get(assembly, 'grey'),
            label=f'{assembly}: {ASSEMBLY_TEXT[assembly]}',
        )
    ax_front.axvline(r * 1e3, color='#ff7f0e', ls='--', label=f'r = {r * 1e3:.0f} mm')
    ax_front.plot(
        design.head_deviation * 1e3,
        design.envelope_area,
        '*',
        color='black',
        ms=16,
        label='chosen design',
    )
    ax_front.annotate(
        f'{design.head_deviation * 1e3:.3f} mm, {design.envelope_width:.2f} x '
        f'{design.envelope_height:.2f} m\nholding torque {design.peak_torque:.0f} N·m',
        (design.head_deviation * 1e3, design.envelope_area),
        textcoords='offset points',
        xytext=(14, 8),
        fontsize=8,
    )
    ax_front.set_xscale('log')
    ax_front.set_xlabel('worst head deviation over ±α, mm (log)')
    ax_front.set_ylabel('envelope area (width x height), m²')
    ax_front.set_title(f'Pareto front (links {req.min_link:.2f}..{req.max_link:.1f} m)')
    ax_front.grid(alpha=0.3, which='both')
    ax_front.legend(fontsize=8)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    logger.info('wrote %s', out)
    return out

"""``spheroplat synth``: synthesise the four-bar for the head-sphere and tilt requirements.

Searches the equal-crank four-bar (l0, l1 = l3, l2) of each assembly for the most compact
linkage that keeps the head centre, h above the rod centre, within r of its neutral point
while the chair tilts to ±α (defaults from ``config/platform.yaml``: limits.head_radius,
limits.tilt, geometry.head_height), and reports it with the Pareto front of envelope
against head deviation. See ``docs/synthesis.md``.

Examples::

    spheroplat synth
    spheroplat synth --json > design.json
    spheroplat synth --plot runs/synth/linkage.png --write-params runs/synth/platform.yaml
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from spheroplat_ros.core.motion.synthesis import Design, Requirements, SynthesisResult

ASSEMBLY_TEXT = {
    'above': 'coupler above the ground pivots',
    'below': 'coupler hanging below the ground pivots',
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``spheroplat synth``."""
    parser.add_argument('--params', type=Path, default=None, metavar='YAML',
                        help='parameters file for h, α and r (default: the shipped '
                             'config/platform.yaml)')
    parser.add_argument('--head-height', type=float, default=None, metavar='M',
                        help='h, rod centre to head centre, m (default geometry.head_height)')
    parser.add_argument('--tilt-deg', type=float, default=None, metavar='DEG',
                        help='α, tilt limit, degrees (default limits.tilt)')
    parser.add_argument('--head-radius', type=float, default=None, metavar='M',
                        help='r, head sphere radius, m (default limits.head_radius)')
    parser.add_argument('--assembly', choices=['above', 'below', 'both'], default='both',
                        help='assemblies to search (default both)')
    parser.add_argument('--min-link', type=float, default=0.10, metavar='M',
                        help='shortest link, ground link included, m (default 0.10)')
    parser.add_argument('--max-link', type=float, default=2.0, metavar='M',
                        help='longest link, m (default 2.0)')
    parser.add_argument('--min-transmission-deg', type=float, default=30.0, metavar='DEG',
                        help='least coupler-crank angle over the range, degrees (default 30)')
    parser.add_argument('--mass', type=float, default=120.0, metavar='KG',
                        help='seat plus operator, kg, for the torque (default 120)')
    parser.add_argument('--com-height', type=float, default=0.5, metavar='M',
                        help='their centre of mass above the rod centre, m (default 0.5)')
    parser.add_argument('--tilt-rate', type=float, default=0.5, metavar='RAD_S',
                        help='tilt rate for the gravity power figure, rad/s (default 0.5)')
    parser.add_argument('--resolution', type=float, default=0.001, metavar='M',
                        help='round the chosen lengths to this, m; 0 keeps them exact '
                             '(default 0.001)')
    parser.add_argument('--rows', type=int, default=41, metavar='N',
                        help='rows of the table over -α..+α (default 41)')
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object instead of the report')
    parser.add_argument('--plot', type=Path, default=None, metavar='PNG',
                        help='draw the trajectories, the linkage and the Pareto front')
    parser.add_argument('--write-params', type=Path, default=None, metavar='YAML',
                        help='write the design as a ROS 2 parameters file')


def requirements_from(args: argparse.Namespace) -> tuple[Requirements, float]:
    """Return the requirements (options over the parameters file) and rod_centre_height (m)."""
    from spheroplat_ros.core.config import load_parameters
    from spheroplat_ros.core.motion.synthesis import Requirements

    params = load_parameters(args.params)
    tilt = (math.radians(args.tilt_deg) if args.tilt_deg is not None
            else float(params['limits.tilt']))
    req = Requirements(
        head_height=(args.head_height if args.head_height is not None
                     else float(params['geometry.head_height'])),
        tilt_limit=tilt,
        head_radius=(args.head_radius if args.head_radius is not None
                     else float(params['limits.head_radius'])),
        min_link=args.min_link, max_link=args.max_link,
        min_transmission=math.radians(args.min_transmission_deg),
        payload_mass=args.mass, com_height=args.com_height, tilt_rate=args.tilt_rate,
    )
    return req, float(params.get('geometry.rod_centre_height', 0.6))


def _geometry_dict(design: Design) -> dict[str, Any]:
    g = design.geometry
    return {'ground_link': g.ground_link, 'input_crank': g.input_crank, 'coupler': g.coupler,
            'output_crank': g.output_crank, 'head_height': g.head_height,
            'assembly': g.assembly, 'rod_centre_height': g.rod_centre_height}


def _envelope_dict(design: Design) -> dict[str, float]:
    return {'width': design.envelope_width, 'height': design.envelope_height,
            'area_m2': design.envelope_area}


def to_json(result: SynthesisResult, rows: int) -> dict[str, Any]:
    """Return the JSON object of ``spheroplat synth --json`` (SI units, angles in rad)."""
    from spheroplat_ros.core.motion.kinematics import PlatformKinematics
    from spheroplat_ros.core.motion.synthesis import design_table

    design, req = result.design, result.requirements
    kin = PlatformKinematics(design.geometry)
    return {
        'geometry': _geometry_dict(design),
        'assembly': design.geometry.assembly,
        'head_deviation_m': design.head_deviation,
        'head_radius_m': req.head_radius,
        'tilt_limit_rad': req.tilt_limit,
        'envelope_m': _envelope_dict(design),
        'crank_torque_nm': {'at_minus_tilt_limit': design.crank_torque[0],
                            'at_plus_tilt_limit': design.crank_torque[1],
                            'peak': design.peak_torque},
        'motor_power_w': design.motor_power,
        'payload': {'mass_kg': req.payload_mass, 'com_height_m': req.com_height,
                    'tilt_rate_rad_s': req.tilt_rate},
        'min_transmission_rad': design.min_transmission,
        'crank_joint_range_rad': list(design.crank_range),
        'pivot_a': [float(v) for v in kin.pivot_a],
        'pivot_d': [float(v) for v in kin.pivot_d],
        'table': design_table(design, req.tilt_limit, rows),
        'pareto': {
            assembly: [{'head_deviation_m': d.head_deviation, 'envelope_m': _envelope_dict(d),
                        'crank_torque_peak_nm': d.peak_torque,
                        'geometry': _geometry_dict(d)} for d in front]
            for assembly, front in result.pareto.items()
        },
        'search': {'min_link_m': req.min_link, 'max_link_m': req.max_link,
                   'min_transmission_rad': req.min_transmission},
    }


def report(result: SynthesisResult) -> str:
    """Return the readable report of ``spheroplat synth``."""
    design, req = result.design, result.requirements
    g = design.geometry
    alpha = math.degrees(req.tilt_limit)
    lines = [
        f'spheroplat synth: h = {req.head_height:.3f} m, α = ±{alpha:.1f}°, '
        f'r = {req.head_radius * 1e3:.1f} mm, links {req.min_link:.2f}..{req.max_link:.2f} m',
        f'chosen: {g.assembly} ({ASSEMBLY_TEXT[g.assembly]})',
        f'  ground link   l0 = {g.ground_link:.4f} m',
        f'  input crank   l1 = {g.input_crank:.4f} m',
        f'  coupler       l2 = {g.coupler:.4f} m',
        f'  output crank  l3 = {g.output_crank:.4f} m',
        f'  head deviation   {design.head_deviation * 1e3:.3f} mm over ±{alpha:.1f}° '
        f'(limit {req.head_radius * 1e3:.1f} mm)',
        f'  envelope         {design.envelope_width:.3f} m wide x '
        f'{design.envelope_height:.3f} m high ({design.envelope_area:.3f} m²)',
        f'  crank range      {design.crank_range[0]:+.4f} .. {design.crank_range[1]:+.4f} rad '
        f'at -α .. +α',
        f'  holding torque   {design.crank_torque[0]:+.1f} N·m at -α, '
        f'{design.crank_torque[1]:+.1f} N·m at +α, peak {design.peak_torque:.1f} N·m '
        f'({req.payload_mass:.0f} kg, centre of mass {req.com_height:.2f} m above S)',
        f'  gravity power    {design.motor_power:.1f} W peak at {req.tilt_rate:.2f} rad/s',
        f'  transmission     >= {math.degrees(design.min_transmission):.1f}°',
        'Pareto front, least envelope for each head-deviation budget:',
        '  assembly  deviation mm  width m  height m  area m²  torque N·m',
    ]
    for assembly, front in result.pareto.items():
        lines += [f'  {assembly:8s}  {d.head_deviation * 1e3:12.2f}  {d.envelope_width:7.3f}  '
                  f'{d.envelope_height:8.3f}  {d.envelope_area:7.3f}  {d.peak_torque:10.1f}'
                  for d in front]
    return '\n'.join(lines)


def _yaml_lines(indent: int, entries: list[tuple[str, Any, str]]) -> list[str]:
    """Return ``name: value  # comment`` lines with the comments aligned."""
    texts = [f'{name}: {value if isinstance(value, str) else repr(value)}'
             for name, value, _ in entries]
    width = max(len(t) for t in texts) + 2
    return [' ' * indent + t.ljust(width) + '# ' + comment
            for t, (_, _, comment) in zip(texts, entries, strict=True)]


def params_yaml(result: SynthesisResult) -> str:
    """Return the design as a ROS 2 parameters file in the ``config/platform.yaml`` layout."""
    design, req = result.design, result.requirements
    g = design.geometry
    return '\n'.join([
        '# spheroplat_ros parameters written by `spheroplat synth`.',
        f'# Design: {g.assembly} assembly ({ASSEMBLY_TEXT[g.assembly]}), head deviation '
        f'{design.head_deviation * 1e3:.3f} mm',
        f'# over ±{math.degrees(req.tilt_limit):.1f}° tilt, envelope '
        f'{design.envelope_width:.3f} m x {design.envelope_height:.3f} m, holding torque '
        f'{design.peak_torque:.0f} N·m',
        f'# ({req.payload_mass:.0f} kg at {req.com_height:.2f} m above the rod centre).',
        '# Units: metres, radians.',
        '/**:',
        '  ros__parameters:',
        '    geometry:',
        *_yaml_lines(6, [
            ('ground_link', g.ground_link, 'l0, m: ground pivots A-D'),
            ('input_crank', g.input_crank, 'l1, m: input crank A-B (crank motor)'),
            ('coupler', g.coupler, 'l2, m: connecting rod B-C, carries the chair'),
            ('output_crank', g.output_crank, 'l3, m: output crank D-C (= l1, equal cranks)'),
            ('head_height', g.head_height, "h, m: rod centre S to the operator's head centre H"),
            ('assembly', g.assembly, "'above' or 'below': coupler above / hanging below A-D"),
            ('rod_centre_height', g.rod_centre_height,
             'm: neutral rod centre above base_link (turntable top)'),
        ]),
        '    limits:',
        *_yaml_lines(6, [
            ('tilt', req.tilt_limit,
             f"α, rad ({math.degrees(req.tilt_limit):.1f}°): chair tilt limit"),
            ('head_radius', req.head_radius, 'r, m: the head centre must stay inside this sphere'),
        ]),
        '',
    ])


def _linkage_lines(kin: Any, crank: float) -> list[tuple[Any, Any]]:
    pose = kin.forward(crank)
    return [(kin.pivot_a, pose.joint_b), (pose.joint_b, pose.joint_c),
            (kin.pivot_d, pose.joint_c), (kin.pivot_a, kin.pivot_d),
            (pose.rod_centre, pose.head)]


def plot(result: SynthesisResult, path: Path) -> None:
    """Draw the design like the seed's Fig. 3, a zoom on the head, and the Pareto front."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    from spheroplat_ros.core.motion.kinematics import PlatformKinematics

    design, req = result.design, result.requirements
    kin = PlatformKinematics(design.geometry)
    h, r, alpha = req.head_height, req.head_radius, req.tilt_limit
    tilt = np.linspace(-alpha, alpha, 401)
    pose = kin.forward(kin.crank_from_tilt(tilt))
    fig, (ax_link, ax_head, ax_front) = plt.subplots(
        1, 3, figsize=(17, 6.5), gridspec_kw={'width_ratios': [1.25, 1.0, 1.15]})

    styles = [(-alpha, '#1f77b4', f'-{math.degrees(alpha):.0f}°', '--'),
              (0.0, 'black', 'neutral', '-'),
              (alpha, '#d62728', f'+{math.degrees(alpha):.0f}°', '--')]
    for angle, colour, label, dash in styles:
        crank = float(kin.crank_from_tilt(angle))
        for k, (p, q) in enumerate(_linkage_lines(kin, crank)):
            ax_link.plot([p[0], q[0]], [p[1], q[1]], dash, color=colour,
                         lw=1.0 if k == 4 else 2.2, alpha=0.8 if k == 4 else 1.0,
                         label=label if k == 0 else None)
        joints = kin.forward(crank)
        ax_link.plot(*np.stack([joints.joint_b, joints.joint_c]).T, 'o', color=colour, ms=5)
    ax_link.plot(*np.stack([kin.pivot_a, kin.pivot_d]).T, 's', color='black', ms=8,
                 label='ground pivots A, D')
    ax_link.plot(pose.rod_centre[:, 0], pose.rod_centre[:, 1], color='#2ca02c', lw=2.5,
                 label='rod centre S trajectory')
    ax_link.plot(pose.head[:, 0], pose.head[:, 1], color='#9467bd', lw=2.5,
                 label='head centre H trajectory (zoom: middle)')
    ax_link.add_patch(plt.Circle((0.0, h), r, fill=False, color='#ff7f0e', lw=1.5))
    cranks = kin.crank_from_tilt(tilt)
    swept = kin.forward(cranks)
    corners = np.concatenate([swept.joint_b, swept.joint_c, kin.pivot_a[None],
                              kin.pivot_d[None]])
    low, high = corners.min(axis=0), corners.max(axis=0)
    ax_link.add_patch(plt.Rectangle(
        tuple(low), *(high - low), fill=False, ls=':', color='grey', lw=1.2,
        label=f'envelope {design.envelope_width:.3f} x {design.envelope_height:.3f} m'))
    ax_link.set_aspect('equal')
    ax_link.grid(alpha=0.3)
    ax_link.set_xlabel('x, m (forward)')
    ax_link.set_ylabel('y, m (up); origin: rod centre at neutral')
    ax_link.set_title(f'{design.geometry.assembly} assembly: l0={kin.geometry.ground_link:.3f}, '
                      f'l1=l3={kin.geometry.input_crank:.3f}, l2={kin.geometry.coupler:.3f} m')
    ax_link.legend(loc='upper center', bbox_to_anchor=(0.5, -0.11), fontsize=8, ncol=3)
    ax_link.set_ylim(float(low[1]) - 0.1, max(h, float(high[1])) + 0.1)

    # zoom on the head: millimetres about its neutral point
    offset_mm = (pose.head - np.array([0.0, h])) * 1e3
    circle = np.linspace(0.0, 2.0 * math.pi, 361)
    ax_head.plot(r * 1e3 * np.cos(circle), r * 1e3 * np.sin(circle), color='#ff7f0e', lw=1.5,
                 label=f'r = {r * 1e3:.0f} mm sphere')
    points = ax_head.scatter(offset_mm[:, 0], offset_mm[:, 1], c=np.degrees(tilt), s=6,
                             cmap='coolwarm', zorder=3)
    fig.colorbar(points, ax=ax_head, label='tilt θ, °', shrink=0.8)
    worst = int(np.argmax(np.hypot(offset_mm[:, 0], offset_mm[:, 1])))
    ax_head.plot(*offset_mm[worst], 'k*', ms=10,
                 label=f'worst {design.head_deviation * 1e3:.3f} mm')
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
        ax_front.plot(dev, area, 'o-', color=colours.get(assembly, 'grey'),
                      label=f'{assembly}: {ASSEMBLY_TEXT[assembly]}')
    ax_front.axvline(r * 1e3, color='#ff7f0e', ls='--', label=f'r = {r * 1e3:.0f} mm')
    ax_front.plot(design.head_deviation * 1e3, design.envelope_area, '*', color='black',
                  ms=16, label='chosen design')
    ax_front.annotate(
        f'{design.head_deviation * 1e3:.3f} mm, {design.envelope_width:.2f} x '
        f'{design.envelope_height:.2f} m\nholding torque {design.peak_torque:.0f} N·m',
        (design.head_deviation * 1e3, design.envelope_area), textcoords='offset points',
        xytext=(14, 8), fontsize=8)
    ax_front.set_xscale('log')
    ax_front.set_xlabel('worst head deviation over ±α, mm (log)')
    ax_front.set_ylabel('envelope area (width x height), m²')
    ax_front.set_title(f'Pareto front (links {req.min_link:.2f}..{req.max_link:.1f} m)')
    ax_front.grid(alpha=0.3, which='both')
    ax_front.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    """Run the synthesis and print, plot and write what the options ask for."""
    from spheroplat_ros.core.motion.kinematics import LinkageError
    from spheroplat_ros.core.motion.synthesis import ASSEMBLIES, synthesise

    req, rod_centre_height = requirements_from(args)
    assemblies = ASSEMBLIES if args.assembly == 'both' else (args.assembly,)
    try:
        result = synthesise(req, assemblies, rod_centre_height=rod_centre_height,
                            resolution=args.resolution)
    except LinkageError as exc:
        print(f'spheroplat synth: {exc}', file=sys.stderr)
        return 1
    if args.plot is not None:
        plot(result, args.plot)
    if args.write_params is not None:
        args.write_params.parent.mkdir(parents=True, exist_ok=True)
        args.write_params.write_text(params_yaml(result))
    if args.json:
        print(json.dumps(to_json(result, args.rows)))
    else:
        print(report(result))
        for what, path in (('plot', args.plot), ('parameters', args.write_params)):
            if path is not None:
                print(f'{what}: {path}')
    return 0

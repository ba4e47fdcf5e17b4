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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``spheroplat synth``."""
    parser.add_argument(
        '--params',
        type=Path,
        default=None,
        metavar='YAML',
        help='parameters file for h, α and r (default: the shipped config/platform.yaml)',
    )
    parser.add_argument(
        '--head-height',
        type=float,
        default=None,
        metavar='M',
        help='h, rod centre to head centre, m (default geometry.head_height)',
    )
    parser.add_argument(
        '--tilt-deg',
        type=float,
        default=None,
        metavar='DEG',
        help='α, tilt limit, degrees (default limits.tilt)',
    )
    parser.add_argument(
        '--head-radius',
        type=float,
        default=None,
        metavar='M',
        help='r, head sphere radius, m (default limits.head_radius)',
    )
    parser.add_argument(
        '--assembly',
        choices=['above', 'below', 'both'],
        default='both',
        help='assemblies to search (default both)',
    )
    parser.add_argument(
        '--min-link',
        type=float,
        default=0.10,
        metavar='M',
        help='shortest link, ground link included, m (default 0.10)',
    )
    parser.add_argument(
        '--max-link', type=float, default=2.0, metavar='M', help='longest link, m (default 2.0)'
    )
    parser.add_argument(
        '--min-transmission-deg',
        type=float,
        default=30.0,
        metavar='DEG',
        help='least coupler-crank angle over the range, degrees (default 30)',
    )
    parser.add_argument(
        '--mass',
        type=float,
        default=120.0,
        metavar='KG',
        help='seat plus operator, kg, for the torque (default 120)',
    )
    parser.add_argument(
        '--com-height',
        type=float,
        default=0.5,
        metavar='M',
        help='their centre of mass above the rod centre, m (default 0.5)',
    )
    parser.add_argument(
        '--tilt-rate',
        type=float,
        default=0.5,
        metavar='RAD_S',
        help='tilt rate for the gravity power figure, rad/s (default 0.5)',
    )
    parser.add_argument(
        '--resolution',
        type=float,
        default=0.001,
        metavar='M',
        help='round the chosen lengths to this, m; 0 keeps them exact (default 0.001)',
    )
    parser.add_argument(
        '--rows',
        type=int,
        default=41,
        metavar='N',
        help='rows of the table over -α..+α (default 41)',
    )
    parser.add_argument(
        '--json', action='store_true', help='print one JSON object instead of the report'
    )
    parser.add_argument(
        '--plot',
        type=Path,
        default=None,
        metavar='PNG',
        help='draw the trajectories, the linkage and the Pareto front',
    )
    parser.add_argument(
        '--write-params',
        type=Path,
        default=None,
        metavar='YAML',
        help='write the design as a ROS 2 parameters file',
    )


def requirements_from(args: argparse.Namespace) -> tuple[Requirements, float]:
    """Return the requirements (options over the parameters file) and rod_centre_height (m)."""
    from spheroplat_ros.core.config import load_parameters
    from spheroplat_ros.core.motion.synthesis import Requirements

    params = load_parameters(args.params)
    tilt = (
        math.radians(args.tilt_deg) if args.tilt_deg is not None else float(params['limits.tilt'])
    )
    req = Requirements(
        head_height=(
            args.head_height
            if args.head_height is not None
            else float(params['geometry.head_height'])
        ),
        tilt_limit=tilt,
        head_radius=(
            args.head_radius
            if args.head_radius is not None
            else float(params['limits.head_radius'])
        ),
        min_link=args.min_link,
        max_link=args.max_link,
        min_transmission=math.radians(args.min_transmission_deg),
        payload_mass=args.mass,
        com_height=args.com_height,
        tilt_rate=args.tilt_rate,
    )
    return req, float(params.get('geometry.rod_centre_height', 0.6))


def _geometry_dict(design: Design) -> dict[str, Any]:
    g = design.geometry
    return {
        'ground_link': g.ground_link,
        'input_crank': g.input_crank,
        'coupler': g.coupler,
        'output_crank': g.output_crank,
        'head_height': g.head_height,
        'assembly': g.assembly,
        'rod_centre_height': g.rod_centre_height,
    }


def _envelope_dict(design: Design) -> dict[str, float]:
    return {
        'width': design.envelope_width,
        'height': design.envelope_height,
        'area_m2': design.envelope_area,
    }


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
        'crank_torque_nm': {
            'at_minus_tilt_limit': design.crank_torque[0],
            'at_plus_tilt_limit': design.crank_torque[1],
            'peak': design.peak_torque,
        },
        'motor_power_w': design.motor_power,
        'payload': {
            'mass_kg': req.payload_mass,
            'com_height_m': req.com_height,
            'tilt_rate_rad_s': req.tilt_rate,
        },
        'min_transmission_rad': design.min_transmission,
        'crank_joint_range_rad': list(design.crank_range),
        'pivot_a': [float(v) for v in kin.pivot_a],
        'pivot_d': [float(v) for v in kin.pivot_d],
        'table': design_table(design, req.tilt_limit, rows),
        'pareto': {
            assembly: [
                {
                    'head_deviation_m': d.head_deviation,
                    'envelope_m': _envelope_dict(d),
                    'crank_torque_peak_nm': d.peak_torque,
                    'geometry': _geometry_dict(d),
                }
                for d in front
            ]
            for assembly, front in result.pareto.items()
        },
        'search': {
            'min_link_m': req.min_link,
            'max_link_m': req.max_link,
            'min_transmission_rad': req.min_transmission,
        },
    }


def report(result: SynthesisResult) -> str:
    """Return the readable report of ``spheroplat synth``."""
    from spheroplat_ros.core.motion.synthesis import ASSEMBLY_TEXT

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
        lines += [
            f'  {assembly:8s}  {d.head_deviation * 1e3:12.2f}  {d.envelope_width:7.3f}  '
            f'{d.envelope_height:8.3f}  {d.envelope_area:7.3f}  {d.peak_torque:10.1f}'
            for d in front
        ]
    return '\n'.join(lines)


def _yaml_lines(indent: int, entries: list[tuple[str, Any, str]]) -> list[str]:
    """Return ``name: value  # comment`` lines with the comments aligned."""
    texts = [
        f'{name}: {value if isinstance(value, str) else repr(value)}' for name, value, _ in entries
    ]
    width = max(len(t) for t in texts) + 2
    return [
        ' ' * indent + t.ljust(width) + '# ' + comment
        for t, (_, _, comment) in zip(texts, entries, strict=True)
    ]


def params_yaml(result: SynthesisResult) -> str:
    """Return the design as a ROS 2 parameters file in the ``config/platform.yaml`` layout."""
    from spheroplat_ros.core.motion.synthesis import ASSEMBLY_TEXT

    design, req = result.design, result.requirements
    g = design.geometry
    return '\n'.join(
        [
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
            *_yaml_lines(
                6,
                [
                    ('ground_link', g.ground_link, 'l0, m: ground pivots A-D'),
                    ('input_crank', g.input_crank, 'l1, m: input crank A-B (crank motor)'),
                    ('coupler', g.coupler, 'l2, m: connecting rod B-C, carries the chair'),
                    (
                        'output_crank',
                        g.output_crank,
                        'l3, m: output crank D-C (= l1, equal cranks)',
                    ),
                    (
                        'head_height',
                        g.head_height,
                        "h, m: rod centre S to the operator's head centre H",
                    ),
                    (
                        'assembly',
                        g.assembly,
                        "'above' or 'below': coupler above / hanging below A-D",
                    ),
                    (
                        'rod_centre_height',
                        g.rod_centre_height,
                        'm: neutral rod centre above base_link (turntable top)',
                    ),
                ],
            ),
            '    limits:',
            *_yaml_lines(
                6,
                [
                    (
                        'tilt',
                        req.tilt_limit,
                        f'α, rad ({math.degrees(req.tilt_limit):.1f}°): chair tilt limit',
                    ),
                    (
                        'head_radius',
                        req.head_radius,
                        'r, m: the head centre must stay inside this sphere',
                    ),
                ],
            ),
            '',
        ]
    )


def run(args: argparse.Namespace) -> int:
    """Run the synthesis and print, plot and write what the options ask for."""
    from spheroplat_ros.core.motion.kinematics import LinkageError
    from spheroplat_ros.core.motion.synthesis import ASSEMBLIES, synthesise

    req, rod_centre_height = requirements_from(args)
    assemblies = ASSEMBLIES if args.assembly == 'both' else (args.assembly,)
    try:
        result = synthesise(
            req, assemblies, rod_centre_height=rod_centre_height, resolution=args.resolution
        )
    except LinkageError as exc:
        print(f'spheroplat synth: {exc}', file=sys.stderr)
        return 1
    if args.plot is not None:
        from spheroplat_ros.viz.synthesis_plot import plot_synthesis

        plot_synthesis(result, args.plot)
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

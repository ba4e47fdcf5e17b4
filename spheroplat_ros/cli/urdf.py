"""``spheroplat urdf``: write the platform's URDF for a parameters file.

The URDF is built from the geometry and limits of the parameters
(:func:`spheroplat_ros.core.motion.urdf_model.build_urdf`). The shipped
``urdf/spheroplat.urdf`` is its output for the shipped ``config/platform.yaml``, and a
test keeps them equal; after a change of the geometry, regenerate it::

    spheroplat urdf -o urdf/spheroplat.urdf
    spheroplat urdf --params-file runs/synth/platform.yaml    # to stdout
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``spheroplat urdf``."""
    parser.add_argument(
        '-o',
        '--output',
        type=Path,
        default=None,
        metavar='FILE',
        help='URDF file to write (default: stdout)',
    )
    parser.add_argument(
        '--params-file',
        '--params',
        dest='params_file',
        type=Path,
        default=None,
        metavar='YAML',
        help='ROS 2 parameters file (default: the shipped config/platform.yaml)',
    )


def run(args: argparse.Namespace) -> int:
    """Write the URDF; exit status 2 if the parameters cannot be read."""
    from spheroplat_ros.core.config import ConfigError, load_parameters
    from spheroplat_ros.core.motion.kinematics import LinkageError
    from spheroplat_ros.core.motion.urdf_model import build_urdf

    try:
        text = build_urdf(load_parameters(args.params_file))
    except (ConfigError, LinkageError, KeyError) as exc:
        print(f'spheroplat urdf: {exc}', file=sys.stderr)
        return 2
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(text, encoding='utf-8')
    return 0

"""``spheroplat``: one console script, one module per subcommand.

Each subcommand lives in ``spheroplat_ros/cli/<name>.py`` and exposes
``add_arguments(parser)`` and ``run(args) -> int``; it is imported only when used,
so ``spheroplat synth`` never pays for rclpy or matplotlib it does not need.
"""

import argparse
import importlib
import importlib.util
import sys

# name -> one-line help; a subcommand is offered once its module exists.
SUBCOMMANDS = {
    'synth': 'synthesise the four-bar linkage for the head-sphere and tilt requirements',
    'evaluate': 'score the motion cueing with a vestibular perception model',
    'bound': 'the least perceived f_x error any cueing controller can reach (lower bounds)',
    'demo': 'run the whole chain (drive, cueing, driver, simulated drives, state)',
    'record': 'record the CAN bus and the ROS side of a run into a run folder',
    'replay': 'put a recorded CAN log back on a bus',
    'animate': 'render a recorded run as a 3D animation (MP4 and GIF)',
    'params': 'print every parameter of config/platform.yaml as markdown (docs/parameters.md)',
    'urdf': "write the platform's URDF for a parameters file",
    'driver': "the driver's lifecycle and services: status, configure, activate, halt, ...",
    'status': 'the platform live: joint states, head deviation, diagnostics of drives and bus',
}


def _available() -> dict[str, str]:
    return {
        name: text
        for name, text in SUBCOMMANDS.items()
        if importlib.util.find_spec(f'spheroplat_ros.cli.{name}') is not None
    }


def build_parser() -> argparse.ArgumentParser:
    """Return the parser with one subparser per available subcommand."""
    parser = argparse.ArgumentParser(prog='spheroplat', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for name, text in _available().items():
        module = importlib.import_module(f'spheroplat_ros.cli.{name}')
        sub_parser = sub.add_parser(name, help=text, description=text)
        module.add_arguments(sub_parser)
        sub_parser.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``spheroplat`` console script."""
    args = build_parser().parse_args(argv)
    return int(args._module.run(args) or 0)


if __name__ == '__main__':
    sys.exit(main())

"""``spheroplat params``: print every parameter of the platform as markdown.

The catalogue of :mod:`spheroplat_ros.catalogue`: name, type, unit, accepted values,
read-only flag and description of each parameter of ``config/platform.yaml``. This is
how ``docs/parameters.md`` is made::

    spheroplat params > docs/parameters.md
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``spheroplat params`` takes no options."""


def run(args: argparse.Namespace) -> int:
    """Print the catalogue as markdown (``docs/parameters.md``)."""
    from spheroplat_ros.catalogue import document

    print(document(), end='')
    return 0

"""Every parameter of ``config/platform.yaml``, gathered from the groups that own them.

Each group lives beside the code that reads its values (see
:mod:`spheroplat_ros.core.parameters`); this module only puts them in one list, in the
order of the file, with the per-joint ones expanded. A test holds ``platform.yaml`` to
:data:`CATALOGUE` (every value has a spec, every spec a value of its type, within its
bounds), and ``docs/parameters.md`` is :func:`document`, written by ``spheroplat params``.
No rclpy here.
"""

from __future__ import annotations

from spheroplat_ros.chain import DEMO_PARAMETERS
from spheroplat_ros.core.can.can_bus import CAN_BUS_PARAMETERS, CAN_CYCLE_PARAMETERS
from spheroplat_ros.core.can.canopen_ids import DRIVE_NODE_ID_PARAMETERS
from spheroplat_ros.core.can.device_description import DEVICE_PARAMETERS
from spheroplat_ros.core.cueing.parameters import CUEING_PARAMETERS
from spheroplat_ros.core.cueing.telemetry import TELEMETRY_PARAMETERS
from spheroplat_ros.core.driver.config import DRIVER_PARAMETERS
from spheroplat_ros.core.driver.supervision import FOLLOWING_ERROR_PARAMETERS
from spheroplat_ros.core.motion.joint_scaling import SCALING_PARAMETERS
from spheroplat_ros.core.motion.kinematics import ACTIVE_JOINTS, GEOMETRY_PARAMETERS
from spheroplat_ros.core.motion.limits import LIMIT_PARAMETERS
from spheroplat_ros.core.parameters import ParameterSpec, by_name, expand, markdown
from spheroplat_ros.core.realtime import CYCLE_CPU_PARAMETERS, RT_PARAMETERS
from spheroplat_ros.core.sim.drive import (
    MOTOR_LIMIT_PARAMETERS,
    SIM_JOINT_PARAMETERS,
    SIM_PARAMETERS,
)
from spheroplat_ros.core.state.platform_state import STATE_PARAMETERS

#: Every parameter, in the order of ``config/platform.yaml``.
CATALOGUE: tuple[ParameterSpec, ...] = (
    *GEOMETRY_PARAMETERS,
    *LIMIT_PARAMETERS,
    *CAN_BUS_PARAMETERS,
    *CAN_CYCLE_PARAMETERS,
    *expand(
        (
            *DRIVE_NODE_ID_PARAMETERS,
            *SCALING_PARAMETERS,
            *FOLLOWING_ERROR_PARAMETERS,
            *MOTOR_LIMIT_PARAMETERS,
            *DEVICE_PARAMETERS,
        ),
        ACTIVE_JOINTS,
    ),
    *RT_PARAMETERS,
    *CYCLE_CPU_PARAMETERS,
    *DRIVER_PARAMETERS,
    *STATE_PARAMETERS,
    *SIM_PARAMETERS,
    *expand(SIM_JOINT_PARAMETERS, ACTIVE_JOINTS),
    *CUEING_PARAMETERS,
    *TELEMETRY_PARAMETERS,
    *DEMO_PARAMETERS,
)
#: :data:`CATALOGUE` by name (building it refuses a name specified twice).
SPECS = by_name(CATALOGUE)

#: The command that writes ``docs/parameters.md``.
REGENERATE = 'python -m spheroplat_ros.cli.main params > docs/parameters.md'


def document() -> str:
    """Return ``docs/parameters.md``: the catalogue as markdown, a table per group."""
    return '\n'.join(
        [
            '# Parameters',
            '',
            f'<!-- Generated from the parameter specs: `{REGENERATE}`',
            '     (`spheroplat params`). Edit the specs in the code, not this file. -->',
            '',
            'Every parameter of `config/platform.yaml`, the one parameters file of the platform:',
            'the nodes load it with `--params-file`, the core and the CLI read it through',
            '`spheroplat_ros.core.config.load_parameters()`. The values, defaults included, are',
            "the file's; each parameter is specified once, beside the code that reads it",
            '(`spheroplat_ros.core.parameters.ParameterSpec`), and a node declares the groups it',
            'reads with these descriptions, ranges and read-only flags and refuses a change',
            'outside them, saying why. Read-only parameters change only with a restart (the',
            "driver's: cleanup, edit, configure). Units: SI, angles in rad; a range is inclusive.",
            '',
            markdown(CATALOGUE),
        ]
    )

"""The floors' plot: what the washout, the best causal plan and the clairvoyant plan tilt for.

It shows ``spheroplat bound --plot``: one panel per shown member of the step and braking
families (:func:`spheroplat_ros.core.runs.cueing_bound.families`), each with the
vehicle's f_x, the force F = −g·sin θ that the washout's tilt renders, the best plan
for the whole family that cannot see the future (tied, onset hidden) and the
clairvoyant plan (m/s², over s), the perceived f_x RMSE of each in the legend.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from spheroplat_ros.core.cueing.washout import CueingConfig
from spheroplat_ros.core.physics import STANDARD_GRAVITY
from spheroplat_ros.core.runs.cueing_bound import (
    TiltEnvelope,
    families,
    least_causal_error,
    least_error,
    onset_index,
)
from spheroplat_ros.core.runs.evaluation import evaluate

logger = logging.getLogger(__name__)

#: The members drawn, by label (see ``families()``).
SHOWN = ('step held 2 s', 'step held 8 s', 'step held 16 s', 'braking from 16 m/s')
#: Line styles of the curves.
LINES: dict[str, dict[str, Any]] = {
    'vehicle': {'color': '0.6', 'lw': 1.0},
    'washout': {'color': 'tab:orange', 'lw': 1.6},
    'causal': {'color': 'tab:blue', 'lw': 1.6},
    'clairvoyant': {'color': 'tab:green', 'lw': 1.2, 'ls': '--'},
}


def plot_floors(params: Mapping[str, Any], path: str | Path) -> Path:
    """Render the :data:`SHOWN` members' plans to a PNG at ``path``; return the path."""
    import dataclasses

    envelope = TiltEnvelope.from_parameters(params)
    config = dataclasses.replace(CueingConfig.from_parameters(params), algorithm='washout')
    fig = Figure(figsize=(12, 7.5))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2).ravel()
    shown = 0
    for labelled in families().values():
        members = [m for _, m in labelled]
        causal = least_causal_error(members, envelope, [onset_index(m, envelope) for m in members])
        for (label, motion), tied in zip(labelled, causal, strict=True):
            if label not in SHOWN:
                continue
            ax = axes[shown]
            shown += 1
            clairvoyant = least_error(motion, envelope)
            washout = evaluate(params, motion, config)
            rms = washout.summary['channels']['specific_force_x']['rms_error']
            curves = (  # time s, force m/s², label, line style
                (motion.time, motion.specific_force[:, 0], 'vehicle', LINES['vehicle']),
                (
                    washout.time,
                    -STANDARD_GRAVITY * np.sin(washout.tilt),
                    f'washout ({rms:.3f})',
                    LINES['washout'],
                ),
                (
                    tied.time_s,
                    tied.force_mps2,
                    f'best causal over the family ({tied.rms_error:.3f})',
                    LINES['causal'],
                ),
                (
                    clairvoyant.time_s,
                    clairvoyant.force_mps2,
                    f'clairvoyant ({clairvoyant.rms_error:.3f})',
                    LINES['clairvoyant'],
                ),
            )
            for time_s, force, name, style in curves:
                ax.plot(time_s, force, label=name, **style)
            ax.axhline(0.0, color='0.85', lw=0.6)
            ax.set_title(f'{label}: perceived f_x RMSE, m/s²', fontsize=10)
            ax.set_xlabel('time, s')
            ax.set_ylabel('f_x, F = −g·sin θ, m/s²')
            low, high = ax.get_ylim()
            forward = float(np.mean(motion.specific_force[:, 0])) > 0.0
            room = 0.45 * (high - low)  # the legend goes where the vehicle's force is not
            ax.set_ylim(low, high + room) if forward else ax.set_ylim(low - room, high)
            ax.legend(fontsize=8, loc='upper right' if forward else 'lower right')
            ax.grid(alpha=0.3)
    fig.suptitle(
        'Tilt coordination at ≤ 3 °/s: what each plan renders (a forward force tilts the '
        'chair back)',
        fontsize=11,
    )
    fig.tight_layout()
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=90)
    logger.info('wrote %s', target)
    return target

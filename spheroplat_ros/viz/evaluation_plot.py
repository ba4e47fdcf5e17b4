"""The evaluation plot: vehicle and platform signals, actual and perceived, over time.

It shows a cueing evaluation (``spheroplat evaluate --plot``).

One column of panels sharing the time axis (s): one per channel of :data:`LABELS` (four
of the scored :data:`~spheroplat_ros.core.runs.evaluation.CHANNELS`; the roll rate ω_x
is scored, not drawn), each with the vehicle's and the platform's signal and what the
vestibular model perceives of each, titled with the channel's scores; and a last panel
with the chair tilt θ and the turntable yaw ψ (°) against the tilt limit, titled with
the share of the workspace used.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from spheroplat_ros.core.runs.evaluation import Evaluation

logger = logging.getLogger(__name__)

#: The panels' channels, top to bottom, and their axis labels.
LABELS = {
    'specific_force_x': 'f_x, m/s² (forward)',
    'specific_force_y': 'f_y, m/s² (left)',
    'angular_velocity_y': 'ω_y, °/s (pitch, nose down)',
    'angular_velocity_z': 'ω_z, °/s (yaw, left)',
}


def plot_evaluation(evaluation: Evaluation, path: str | Path) -> Path:
    """Render vehicle vs platform, actual and perceived, and the joints, to a PNG."""
    s = evaluation.summary
    names = list(LABELS)
    fig = Figure(figsize=(11, 13))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(names) + 1, 1, sharex=True)
    t = evaluation.time
    for ax, name in zip(axes, names, strict=False):
        k = 1.0 if name.startswith('specific') else 180.0 / math.pi
        c = s['channels'][name]
        ax.plot(t, k * evaluation.vehicle[name], color='0.7', lw=0.8, label='vehicle')
        ax.plot(
            t,
            k * evaluation.platform[name],
            color='tab:orange',
            lw=0.8,
            alpha=0.8,
            label='platform',
        )
        ax.plot(
            t,
            k * evaluation.vehicle_perceived[name],
            color='k',
            lw=1.6,
            label='vehicle, perceived',
        )
        ax.plot(
            t,
            k * evaluation.platform_perceived[name],
            color='tab:red',
            lw=1.6,
            ls='--',
            label='platform, perceived',
        )
        corr = c['correlation']
        rendered = 'rendered' if name in s['rendered_channels'] else 'not rendered'
        ax.set_ylabel(LABELS[name])
        ax.set_title(
            f'{name} ({rendered}): RMS error {c["rms_error"]:.3g}, '
            f'correlation {"–" if corr is None else f"{corr:.2f}"}, '
            f'false cues {c["false_cues"]}',
            fontsize=9,
        )
        ax.grid(alpha=0.3)
    axes[0].legend(loc='upper right', fontsize=8, ncol=4)
    ax = axes[-1]
    ax.plot(t, np.degrees(evaluation.tilt), color='tab:blue', label='chair tilt θ, °')
    ax.plot(t, np.degrees(evaluation.yaw), color='tab:green', label='turntable ψ, °')
    ws = s['workspace']
    for sign in (-1, 1):
        ax.axhline(sign * ws['tilt_limit_deg'], color='tab:blue', ls=':', lw=0.8)
    ax.set_ylabel('joints, °')
    ax.set_xlabel('time, s')
    ax.legend(loc='upper right', fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(
        f'workspace: tilt {100 * ws["tilt_fraction"]:.0f} % of the limit, crank speed '
        f'{100 * ws["crank_velocity_fraction"]:.0f} %, yaw speed '
        f'{100 * ws["yaw_velocity_fraction"]:.0f} %',
        fontsize=9,
    )
    fig.suptitle(f'{s["manoeuvre"]} ({s["mode"]} mode): {s["description"]}')
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    logger.info('wrote %s', out)
    return out

"""The run plot: vehicle signals against setpoints and measured joints, over time.

One column of panels sharing the time axis (s since the run's start):

1. vehicle specific force, x (forward) and y (left), m/s², FLU as in vehicle.csv;
2. vehicle angular velocity, x (roll rate) and z (yaw rate), deg/s;
3. chair tilt θ (deg, positive forward): from the crank setpoint and the measured crank;
4. turntable yaw ψ (deg): setpoint and measured;
5. the head centre's distance from its neutral point (mm) against the sphere radius r.

The same panel functions draw the animation's side panels, so the plot and the video
always show the same curves.

>>> import tempfile, pathlib
>>> from spheroplat_ros.core.runs.run_folder import RunFolder
>>> # plot_run(RunFolder('runs/demo'), pathlib.Path('runs/demo/plot.png'))
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from spheroplat_ros.core.motion.kinematics import (
    LinkageGeometry,
    PlatformKinematics,
    UnreachableError,
)
from spheroplat_ros.core.runs.run_folder import RunFolder, Table

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: Line colours: setpoints dashed in the measured curve's colour.
COLOUR_FORCE_X = 'tab:blue'
COLOUR_FORCE_Y = 'tab:orange'
COLOUR_RATE_X = 'tab:purple'
COLOUR_RATE_Z = 'tab:green'
COLOUR_TILT = 'tab:red'
COLOUR_YAW = 'tab:blue'
COLOUR_DEVIATION = 'tab:brown'


@dataclass(frozen=True)
class RunSeries:
    """A run's tables with the derived curves the pictures need (angles in rad).

    ``setpoint_tilt`` and ``measured_tilt`` are the chair tilt θ from the setpoint's and
    the measured crank (NaN where the crank is out of the linkage's reach).
    """

    params: dict[str, Any]
    kinematics: PlatformKinematics
    tables: dict[str, Table]
    setpoint_tilt: FloatArray
    measured_tilt: FloatArray

    @classmethod
    def from_folder(cls, folder: RunFolder) -> RunSeries:
        """Read a run folder's parameters and tables."""
        params = folder.read_parameters()
        kinematics = PlatformKinematics(LinkageGeometry.from_parameters(params))
        tables = folder.read_tables()
        return cls(
            params,
            kinematics,
            tables,
            safe_tilt(kinematics, tables['setpoint']['crank_rad']),
            safe_tilt(kinematics, tables['joint_states']['crank_rad']),
        )

    @property
    def head_radius_m(self) -> float:
        """limits.head_radius, the radius r of the head-centre sphere (m)."""
        return float(self.params.get('limits.head_radius', math.nan))

    @property
    def tilt_limit_rad(self) -> float:
        """limits.tilt, the chair tilt limit α (rad)."""
        return float(self.params.get('limits.tilt', math.nan))

    def time_span(self) -> tuple[float, float]:
        """(first, last) time (s) over every table that has rows; (0, 0) for none."""
        times = [t.time_s for t in self.tables.values() if len(t)]
        if not times:
            return 0.0, 0.0
        return min(float(t[0]) for t in times), max(float(t[-1]) for t in times)


def safe_tilt(kinematics: PlatformKinematics, crank: FloatArray) -> FloatArray:
    """Chair tilt (rad) for each crank angle (rad); NaN where the linkage cannot reach."""
    tilt = np.full(np.shape(crank), math.nan)
    finite = np.isfinite(crank)
    try:
        tilt[finite] = kinematics.tilt(crank[finite])
    except UnreachableError:
        for index in np.flatnonzero(finite):
            try:
                tilt[index] = float(kinematics.tilt(crank[index]))
            except UnreachableError:
                continue
    return tilt


def _deg(values: FloatArray) -> FloatArray:
    return np.degrees(values)


def _no_data(ax: Axes, what: str) -> None:
    ax.text(
        0.5,
        0.5,
        f'no {what} recorded',
        transform=ax.transAxes,
        ha='center',
        va='center',
        color='0.5',
    )


def draw_vehicle_force(ax: Axes, series: RunSeries, *, legend: bool = True) -> None:
    """Panel 1: vehicle specific force x, y (m/s², FLU), gravity's z left out."""
    vehicle = series.tables['vehicle']
    if not len(vehicle):
        _no_data(ax, 'vehicle input')
    else:
        ax.plot(
            vehicle.time_s,
            vehicle['specific_force_x_mps2'],
            color=COLOUR_FORCE_X,
            lw=1.0,
            label='$f_x$ forward',
        )
        ax.plot(
            vehicle.time_s,
            vehicle['specific_force_y_mps2'],
            color=COLOUR_FORCE_Y,
            lw=1.0,
            label='$f_y$ left',
        )
    ax.axhline(0.0, color='0.7', lw=0.6)
    ax.set_ylabel('vehicle\nforce (m/s²)')
    if legend and len(vehicle):
        ax.legend(loc='upper right', fontsize='x-small', ncol=2)


def draw_vehicle_rate(ax: Axes, series: RunSeries, *, legend: bool = True) -> None:
    """Panel 2: vehicle angular velocity about x (roll) and z (yaw), deg/s."""
    vehicle = series.tables['vehicle']
    if not len(vehicle):
        _no_data(ax, 'vehicle input')
    else:
        ax.plot(
            vehicle.time_s,
            _deg(vehicle['angular_velocity_x_radps']),
            color=COLOUR_RATE_X,
            lw=1.0,
            label='$ω_x$ roll',
        )
        ax.plot(
            vehicle.time_s,
            _deg(vehicle['angular_velocity_z_radps']),
            color=COLOUR_RATE_Z,
            lw=1.0,
            label='$ω_z$ yaw',
        )
    ax.axhline(0.0, color='0.7', lw=0.6)
    ax.set_ylabel('vehicle\nrate (deg/s)')
    if legend and len(vehicle):
        ax.legend(loc='upper right', fontsize='x-small', ncol=2)


def draw_tilt(ax: Axes, series: RunSeries, *, legend: bool = True) -> None:
    """Panel 3: chair tilt θ (deg, + forward) from the crank: setpoint and measured."""
    setpoint, measured = series.tables['setpoint'], series.tables['joint_states']
    if len(measured):
        ax.plot(
            measured.time_s,
            _deg(series.measured_tilt),
            color=COLOUR_TILT,
            lw=1.4,
            label='measured',
        )
    if len(setpoint):
        ax.plot(
            setpoint.time_s,
            _deg(series.setpoint_tilt),
            color='k',
            lw=0.9,
            ls='--',
            label='setpoint',
        )
    if not (len(setpoint) or len(measured)):
        _no_data(ax, 'setpoint or joint state')
    limit = series.tilt_limit_rad
    if math.isfinite(limit):
        for sign in (-1.0, 1.0):
            ax.axhline(sign * math.degrees(limit), color='0.6', lw=0.7, ls=':')
    ax.axhline(0.0, color='0.7', lw=0.6)
    ax.set_ylabel('chair tilt θ\n(deg, + fwd)')
    if legend and (len(setpoint) or len(measured)):
        ax.legend(loc='upper right', fontsize='x-small', ncol=2)


def draw_yaw(ax: Axes, series: RunSeries, *, legend: bool = True) -> None:
    """Panel 4: turntable yaw ψ (deg): setpoint and measured."""
    setpoint, measured = series.tables['setpoint'], series.tables['joint_states']
    if len(measured):
        ax.plot(
            measured.time_s, _deg(measured['yaw_rad']), color=COLOUR_YAW, lw=1.4, label='measured'
        )
    if len(setpoint):
        ax.plot(
            setpoint.time_s,
            _deg(setpoint['yaw_rad']),
            color='k',
            lw=0.9,
            ls='--',
            label='setpoint',
        )
    if not (len(setpoint) or len(measured)):
        _no_data(ax, 'setpoint or joint state')
    ax.axhline(0.0, color='0.7', lw=0.6)
    ax.set_ylabel('turntable\nyaw ψ (deg)')
    if legend and (len(setpoint) or len(measured)):
        ax.legend(loc='upper right', fontsize='x-small', ncol=2)


def draw_deviation(ax: Axes, series: RunSeries, *, legend: bool = True) -> None:
    """Panel 5: head-centre deviation from neutral (mm) against the radius r (mm)."""
    head = series.tables['head_pose']
    if len(head):
        ax.plot(
            head.time_s,
            1000.0 * head['deviation_m'],
            color=COLOUR_DEVIATION,
            lw=1.2,
            label='head deviation',
        )
    else:
        _no_data(ax, 'head pose')
    radius = series.head_radius_m
    if math.isfinite(radius):
        ax.axhline(1000.0 * radius, color='tab:red', lw=0.9, ls=':', label='sphere radius r')
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel('head\ndeviation (mm)')
    if legend and len(head):
        ax.legend(loc='upper right', fontsize='x-small', ncol=2)


#: The panels of the run plot, top to bottom.
PANELS = (draw_vehicle_force, draw_vehicle_rate, draw_tilt, draw_yaw, draw_deviation)


def plot_run(
    series: RunSeries,
    path: str | Path,
    *,
    title: str = '',
    size_in: tuple[float, float] = (11.0, 10.0),
    dpi: int = 110,
) -> Path:
    """Draw the run plot (:data:`PANELS`) and save it as a PNG at ``path``."""
    figure = Figure(figsize=size_in, dpi=dpi, layout='constrained')
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(PANELS), 1, sharex=True)
    for ax, panel in zip(axes, PANELS, strict=True):
        panel(ax, series)
        ax.grid(True, lw=0.4, alpha=0.5)
    start, end = series.time_span()
    if end > start:
        axes[-1].set_xlim(start, end)
    axes[-1].set_xlabel('time since the run started (s)')
    figure.suptitle(title or 'Vehicle input, platform setpoints and measured joints')
    out = Path(path)
    figure.savefig(out)
    logger.info('wrote %s', out)
    return out


def summary(series: RunSeries) -> Mapping[str, float]:
    """Extremes of the run in readable units: max |tilt| (deg), |yaw| (deg), deviation (mm)."""
    measured = series.tables['joint_states']
    head = series.tables['head_pose']

    def peak(values: FloatArray) -> float:
        finite = values[np.isfinite(values)]
        return float(np.max(np.abs(finite))) if finite.size else math.nan

    return {
        'max_abs_tilt_deg': math.degrees(peak(series.measured_tilt)),
        'max_abs_yaw_deg': math.degrees(peak(measured['yaw_rad'])),
        'max_head_deviation_mm': 1000.0 * peak(head['deviation_m']),
    }

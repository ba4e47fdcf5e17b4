"""The platform in 3D over a recorded run, rendered to MP4 and GIF (the seed's animation).

Each frame shows, from the geometry in the run's ``params.yaml`` and the measured joints
in ``joint_states.csv``:

* left, in 3D (base_link, m): the turntable disc, the posts and ground pivots, the four
  links, the chair, a simple operator (torso, head, arms, legs), the head centre and its
  r-sphere, and the envelope swept so far (faint ghosts of the links and the paths of
  the joints B, C and the head);
* right: the vehicle signal, the chair tilt and the yaw (setpoint dashed, measured solid)
  with a moving time cursor, and a close-up of the head centre in the linkage plane
  (mm) inside its sphere of radius r, which at full scale is a dot.

The bodies come from :func:`spheroplat_ros.core.motion.platform_markers.platform_markers`, the
same specs the state node publishes to RViz, so the video and RViz cannot disagree.

Frames are taken every 1/fps s of the run (the joints interpolated linearly), written to
an H.264 MP4 with ImageIO's ffmpeg plugin; the GIF keeps every ``gif_every``-th frame,
scaled to ``gif_width_px``, converted from the MP4 by the ffmpeg binary that
imageio-ffmpeg ships (a palette pass, then the GIF).

>>> frame_times(0.0, 1.0, fps=10.0).size
11
"""

from __future__ import annotations

import logging
import math
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle
from mpl_toolkits.mplot3d.art3d import Line3D, Line3DCollection, Poly3DCollection
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from spheroplat_ros.core.motion.kinematics import PlatformKinematics
from spheroplat_ros.core.motion.platform_markers import (
    BodyDimensions,
    MarkerSpec,
    Shape,
    linkage_points,
    platform_markers,
)
from spheroplat_ros.viz.run_plot import (
    RunSeries,
    draw_tilt,
    draw_vehicle_force,
    draw_yaw,
)

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
#: progress(frames done, frames in all)
Progress = Callable[[int, int], None]

#: Smallest joint motion (rad) between two ghosts of the swept envelope.
GHOST_STEP_RAD = math.radians(0.5)
#: Frame size of the MP4 (px); both divisible by 16 for H.264's macro blocks.
FRAME_SIZE_PX = (1280, 720)
_DPI = 100


@dataclass(frozen=True)
class AnimationOptions:
    """How to render: frame rate (frames/s of run time), span (s) and the GIF's reduction.

    ``duration_s`` None renders to the end of the joint states; ``start_s`` is the run
    time of the first frame. ``gif_every`` keeps every n-th frame in the GIF (so its
    rate is fps / gif_every), ``gif_width_px`` its width (height to scale, even).
    """

    fps: float = 12.0
    start_s: float = 0.0
    duration_s: float | None = None
    gif_every: int = 2
    gif_width_px: int = 640
    envelope_every_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and self.fps > 0.0):
            raise ValueError(f'fps must be positive, got {self.fps!r}')
        if self.duration_s is not None and not self.duration_s >= 0.0:
            raise ValueError(f'duration must be >= 0 s, got {self.duration_s!r}')
        if self.gif_every < 1 or self.gif_width_px < 16:
            raise ValueError('gif_every must be >= 1 and gif_width_px >= 16')


@dataclass(frozen=True)
class AnimationResult:
    """What was written: paths, frame counts and the rendering time (s)."""

    mp4: Path | None
    gif: Path | None
    frames: int
    gif_frames: int
    fps: float
    render_s: float


def frame_times(start_s: float, end_s: float, fps: float) -> FloatArray:
    """Run times (s) of the frames: every 1/fps s from ``start_s`` up to ``end_s``."""
    if end_s < start_s:
        return np.empty(0)
    count = math.floor((end_s - start_s) * fps + 1e-9) + 1
    return start_s + np.arange(count) / fps


def gif_frame_count(frames: int, every: int) -> int:
    """Frames the GIF keeps from ``frames`` MP4 frames, keeping every ``every``-th."""
    return (frames + every - 1) // every


def interpolate_joints(series: RunSeries, times: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Measured (yaw, crank) in rad at ``times`` (s); setpoints when nothing was measured."""
    table = series.tables['joint_states']
    if len(table) == 0:
        logger.warning('no joint states recorded: animating the setpoints instead')
        table = series.tables['setpoint']
    if len(table) == 0:
        raise ValueError('the run has neither joint states nor setpoints to animate')
    t = table.time_s
    yaw = np.interp(times, t, np.unwrap(table['yaw_rad']))
    crank = np.interp(times, t, table['crank_rad'])
    low, high = series.kinematics.reachable_crank
    return yaw, np.clip(crank, low + 1e-6, high - 1e-6)


# ---------------------------------------------------------------------- 3D primitives
def _rotation(spec: MarkerSpec) -> Rotation:
    return Rotation.from_quat(spec.orientation)


def box_faces(spec: MarkerSpec) -> list[FloatArray]:
    """Return the six faces (4×3 vertices each, m) of a CUBE marker."""
    half = np.asarray(spec.scale) / 2.0
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    corners = _rotation(spec).apply(signs * half) + np.asarray(spec.position)
    faces = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
    return [corners[list(face)] for face in faces]


_U, _V = np.meshgrid(np.linspace(0.0, 2.0 * math.pi, 13), np.linspace(0.0, math.pi, 8))
_UNIT_SPHERE = np.stack([np.cos(_U) * np.sin(_V), np.sin(_U) * np.sin(_V), np.cos(_V)], -1)


def ellipsoid_faces(spec: MarkerSpec) -> list[FloatArray]:
    """Quads (m) of a low-resolution mesh of a SPHERE marker (an ellipsoid by its scale)."""
    points = _UNIT_SPHERE * (np.asarray(spec.scale) / 2.0)
    points = _rotation(spec).apply(points.reshape(-1, 3)).reshape(points.shape)
    points = points + np.asarray(spec.position)
    rows, cols = points.shape[:2]
    return [
        np.array([points[i, j], points[i, j + 1], points[i + 1, j + 1], points[i + 1, j]])
        for i in range(rows - 1)
        for j in range(cols - 1)
    ]


def disc_faces(spec: MarkerSpec, sides: int = 48) -> list[FloatArray]:
    """Top and bottom faces (m) of a flat CYLINDER marker such as the turntable."""
    angles = np.linspace(0.0, 2.0 * math.pi, sides, endpoint=False)
    radius_x, radius_y, thickness = (float(v) for v in spec.scale)
    rotation = _rotation(spec)
    faces = []
    for z in (-thickness / 2.0, thickness / 2.0):
        ring = np.stack(
            [
                radius_x / 2.0 * np.cos(angles),
                radius_y / 2.0 * np.sin(angles),
                np.full_like(angles, z),
            ],
            -1,
        )
        faces.append(rotation.apply(ring) + np.asarray(spec.position))
    return faces


def cylinder_ends(spec: MarkerSpec) -> FloatArray:
    """Return the two end points (2×3, m) of a CYLINDER marker along its local z axis."""
    half = np.array([[0.0, 0.0, -spec.scale[2] / 2.0], [0.0, 0.0, spec.scale[2] / 2.0]])
    return np.asarray(_rotation(spec).apply(half) + np.asarray(spec.position))


def operator_limbs(
    kinematics: PlatformKinematics, dimensions: BodyDimensions, yaw: float, crank: float
) -> list[FloatArray]:
    """Arms and legs of the operator as polylines (m), fixed in the chair's frame.

    The chair frame sits at the rod centre S, x forward and z along the backrest; the
    legs run forward along the seat then down, the arms from the shoulders forward.
    """
    points = linkage_points(kinematics, yaw, crank)
    chair = Rotation.from_quat(kinematics.chair_quaternion(yaw, crank))
    seat = dimensions.seat_height + dimensions.seat_size[2] / 2.0
    shoulder = dimensions.torso_height + dimensions.torso_size[2] * 0.35
    half_hip = dimensions.seat_size[1] * 0.22
    half_shoulder = dimensions.torso_size[1] * 0.5
    limbs = []
    for side in (-1.0, 1.0):
        leg = [
            (0.0, side * half_hip, seat + 0.06),
            (0.42, side * half_hip, seat + 0.06),
            (0.50, side * half_hip, seat - 0.40),
            (0.62, side * half_hip, seat - 0.42),
        ]
        arm = [
            (0.0, side * half_shoulder, shoulder),
            (0.18, side * half_shoulder, shoulder - 0.25),
            (0.42, side * half_shoulder * 0.8, shoulder - 0.22),
        ]
        for polyline in (leg, arm):
            local = np.asarray(polyline, dtype=np.float64)
            limbs.append(chair.apply(local) + points['S'])
    return limbs


def plane_to_base_many(
    kinematics: PlatformKinematics, yaw: FloatArray, points: FloatArray
) -> FloatArray:
    """Linkage-plane points ``(n, 2)`` (m) at yaws ``(n,)`` (rad) to base_link ``(n, 3)`` (m)."""
    x, up = points[:, 0], points[:, 1] + kinematics.geometry.rod_centre_height
    return np.column_stack([np.cos(yaw) * x, np.sin(yaw) * x, up])


#: Drawing order of the bodies (the 3D axes paints in this order, back to front).
ZORDER = {
    'floor': 0.0,
    'turntable': 1.0,
    'ghosts': 1.5,
    'posts': 2.0,
    'ground_link': 2.0,
    'paths': 2.5,
    'input_crank': 3.0,
    'coupler': 3.0,
    'output_crank': 3.0,
    'chair': 4.0,
    'operator': 5.0,
    'limbs': 6.0,
    'head_sphere': 7.0,
    'head_centre': 7.5,
}


def _rgba(colour: Sequence[float], alpha: float | None = None) -> tuple[float, ...]:
    r, g, b, a = colour
    return (r, g, b, a if alpha is None else alpha)


class PlatformScene:
    """The 3D axes' artists, built once and moved each frame (no re-creation)."""

    def __init__(
        self,
        ax: Any,
        series: RunSeries,
        yaw: FloatArray,
        crank: FloatArray,
        times: FloatArray,
        envelope_every_s: float,
    ) -> None:
        self.ax = ax
        self.kinematics = kin = series.kinematics
        self.dimensions = BodyDimensions.from_geometry(kin.geometry)
        self.head_radius = series.head_radius_m
        self._polys: dict[tuple[str, int], Poly3DCollection] = {}
        self._lines: dict[tuple[str, int], Line3D] = {}
        # The envelope: joint paths over the whole run, and ghosts every few frames.
        plane = kin.forward(crank)
        self.paths = {
            'B': plane_to_base_many(kin, yaw, plane.joint_b),
            'C': plane_to_base_many(kin, yaw, plane.joint_c),
            'H': plane_to_base_many(kin, yaw, plane.head),
        }
        period = (
            max(1, round(envelope_every_s / max(np.diff(times).mean(), 1e-9)))
            if times.size > 1
            else 1
        )
        # A ghost every ``period`` frames, unless the linkage has hardly moved since the
        # last one (resting poses would stack up into a dark smear): ghost_upto[i] is how
        # many ghosts frame i shows.
        self.ghost_segments: list[list[FloatArray]] = []
        self.ghost_upto = np.zeros(times.size, dtype=int)
        last: tuple[float, float] | None = None
        for i in range(times.size):
            pose = (float(yaw[i]), float(crank[i]))
            if i % period == 0 and (
                last is None
                or max(abs(pose[0] - last[0]), abs(pose[1] - last[1])) > GHOST_STEP_RAD
            ):
                self.ghost_segments.append(self._ghost(*pose))
                last = pose
            self.ghost_upto[i] = len(self.ghost_segments)
        self._path_lines = {
            name: ax.plot([], [], [], lw=0.9, alpha=0.55, color=colour, zorder=ZORDER['paths'])[0]
            for name, colour in (
                ('B', (0.85, 0.3, 0.1)),
                ('C', (0.2, 0.45, 0.85)),
                ('H', (0.6, 0.1, 0.8)),
            )
        }
        self._ghosts = Line3DCollection(
            [], colors=[(0.3, 0.3, 0.3, 0.08)], linewidths=1.0, zorder=ZORDER['ghosts']
        )
        ax.add_collection3d(self._ghosts, autolim=False)
        self._limbs = [
            ax.plot(
                [],
                [],
                [],
                lw=5.0,
                color=(0.25, 0.35, 0.6),
                solid_capstyle='round',
                zorder=ZORDER['limbs'],
            )[0]
            for _ in range(4)
        ]
        self._set_limits()

    def _ghost(self, yaw: float, crank: float) -> list[FloatArray]:
        p = linkage_points(self.kinematics, float(yaw), float(crank))
        return [np.array([p['A'], p['B'], p['C'], p['D']]), np.array([p['S'], p['H']])]

    def _set_limits(self) -> None:
        """Fix the view: equal scale, a floor grid and a height ruler instead of panes."""
        ax = self.ax
        g = self.kinematics.geometry
        reach = (
            max(
                self.dimensions.turntable_radius,
                float(np.max(np.linalg.norm(self.paths['H'][:, :2], axis=1)))
                if len(self.paths['H'])
                else 0.0,
            )
            + 0.1
        )
        top = g.rod_centre_height + g.head_height + 0.2
        floor = -self.dimensions.turntable_thickness
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_zlim(floor, top)
        ax.set_box_aspect((2 * reach, 2 * reach, top - floor), zoom=1.25)
        ax.set_axis_off()
        ax.view_init(elev=16.0, azim=-60.0)
        # Floor grid (0.25 m) the turntable turns on.
        ticks = np.arange(-math.floor(reach / 0.25) * 0.25, reach + 1e-9, 0.25)
        grid = [np.array([[t, -reach, floor], [t, reach, floor]]) for t in ticks]
        grid += [np.array([[-reach, t, floor], [reach, t, floor]]) for t in ticks]
        floor_z = ZORDER['floor']
        ax.add_collection3d(
            Line3DCollection(grid, colors=[(0.6, 0.6, 0.6, 0.35)], linewidths=0.6, zorder=floor_z),
            autolim=False,
        )
        # base_link's +x (the yaw reference) as a mark beside the turntable.
        ring = self.dimensions.turntable_radius
        ax.plot(
            [ring * 1.05, ring * 1.3],
            [0, 0],
            [floor, floor],
            color='tab:red',
            lw=2.0,
            zorder=floor_z,
        )
        ax.text(ring * 1.34, 0.0, floor, '+x', color='tab:red', fontsize=8, zorder=floor_z)
        # Height ruler at the left corner, labelled every 0.5 m.
        corner = (-reach, -reach)
        ax.plot(
            [corner[0]] * 2,
            [corner[1]] * 2,
            [0.0, math.floor(top * 2) / 2],
            color='0.35',
            lw=1.0,
            zorder=floor_z,
        )
        for height in np.arange(0.0, top, 0.5):
            ax.plot(
                [corner[0], corner[0] + 0.06],
                [corner[1]] * 2,
                [height] * 2,
                color='0.35',
                lw=1.0,
                zorder=floor_z,
            )
            ax.text(
                corner[0] + 0.09,
                corner[1],
                height,
                f'{height:.1f} m',
                fontsize=7,
                color='0.3',
                va='center',
                zorder=floor_z,
            )
        head_z = g.rod_centre_height + g.head_height
        ax.text2D(
            0.02,
            0.02,
            f'grid 0.25 m · turntable Ø {2 * ring:.2f} m · head centre '
            f'{head_z:.2f} m above base_link',
            transform=ax.transAxes,
            fontsize=7,
            color='0.35',
        )

    def _poly(
        self,
        key: tuple[str, int],
        faces: list[FloatArray],
        colour: tuple[float, ...],
        edge: bool = False,
    ) -> None:
        artist = self._polys.get(key)
        if artist is None:
            artist = Poly3DCollection(
                faces,
                linewidths=0.3 if edge else 0.0,
                edgecolors=(0.1, 0.1, 0.1, 0.4) if edge else 'none',
                zorder=ZORDER.get(key[0], 3.0),
            )
            self.ax.add_collection3d(artist, autolim=False)
            self._polys[key] = artist
        else:
            artist.set_verts(faces)
        artist.set_facecolor(colour)

    def _line(
        self, key: tuple[str, int], points: FloatArray, colour: tuple[float, ...], width: float
    ) -> None:
        artist = self._lines.get(key)
        if artist is None:
            artist = self.ax.plot(
                [], [], [], lw=width, solid_capstyle='round', zorder=ZORDER.get(key[0], 3.0)
            )[0]
            self._lines[key] = artist
        artist.set_data_3d(points[:, 0], points[:, 1], points[:, 2])
        artist.set_color(colour)

    def update(self, index: int, yaw: float, crank: float) -> None:
        """Move every body to (yaw, crank) in rad; grow the envelope up to frame ``index``."""
        specs = platform_markers(
            self.kinematics, self.dimensions, yaw, crank, head_radius=self.head_radius, trail=[]
        )
        for spec in specs:
            key = (spec.namespace, spec.marker_id)
            if spec.shape is Shape.CUBE:
                self._poly(key, box_faces(spec), _rgba(spec.colour), edge=True)
            elif spec.shape is Shape.SPHERE and spec.namespace == 'operator':
                self._poly(key, ellipsoid_faces(spec), _rgba(spec.colour, 0.9))
            elif spec.shape is Shape.SPHERE:
                # The head centre (a dot) and its r-sphere: markers, sized for the eye.
                ends = np.asarray([spec.position])
                size = 4.0 if spec.namespace == 'head_centre' else 11.0
                artist = self._lines.get(key)
                if artist is None:
                    artist = self.ax.plot(
                        [], [], [], ls='none', marker='o', ms=size, zorder=ZORDER.get(key[0], 7.0)
                    )[0]
                    self._lines[key] = artist
                artist.set_data_3d(ends[:, 0], ends[:, 1], ends[:, 2])
                artist.set_color(_rgba(spec.colour, 1.0 if size < 5 else 0.45))
            elif spec.shape is Shape.CYLINDER and spec.namespace == 'turntable':
                self._poly(key, disc_faces(spec), _rgba(spec.colour, 0.55))
            elif spec.shape is Shape.CYLINDER:
                width = 3.0 if spec.namespace in ('posts', 'ground_link') else 5.0
                self._line(key, cylinder_ends(spec), _rgba(spec.colour), width)
        for artist, limb in zip(
            self._limbs, operator_limbs(self.kinematics, self.dimensions, yaw, crank), strict=True
        ):
            artist.set_data_3d(limb[:, 0], limb[:, 1], limb[:, 2])
        for name, line in self._path_lines.items():
            path = self.paths[name][: index + 1]
            line.set_data_3d(path[:, 0], path[:, 1], path[:, 2])
        ghosts = self.ghost_segments[: self.ghost_upto[index]]
        self._ghosts.set_segments([segment for pair in ghosts for segment in pair])


class HeadCloseUp:
    """The head centre in the linkage plane, relative to neutral (mm), inside the r-circle."""

    def __init__(self, ax: Any, series: RunSeries, crank: FloatArray) -> None:
        kin = series.kinematics
        head = kin.forward(crank).head
        self.points_mm = np.column_stack([head[:, 0], head[:, 1] - kin.geometry.head_height])
        self.points_mm *= 1000.0
        self.deviation_mm = np.hypot(self.points_mm[:, 0], self.points_mm[:, 1])
        radius_mm = 1000.0 * series.head_radius_m
        span = max(1.3 * radius_mm, 1.1 * float(np.max(np.abs(self.points_mm))), 1.0)
        ax.add_patch(
            Circle(
                (0.0, 0.0),
                radius_mm,
                facecolor=(0.1, 0.8, 0.2, 0.15),
                edgecolor=(0.1, 0.6, 0.2),
                lw=1.0,
                label=f'r = {radius_mm:.0f} mm',
            )
        )
        self.radius_mm = radius_mm
        self._trace = ax.plot([], [], color=(0.6, 0.1, 0.8), lw=0.9, alpha=0.7)[0]
        self._dot = ax.plot([], [], 'o', color='k', ms=4)[0]
        self._text = ax.text(0.03, 0.95, '', transform=ax.transAxes, va='top', fontsize=8)
        ax.set_xlim(-span, span)
        ax.set_ylim(-span, span)
        ax.set_aspect('equal')
        ax.set_xlabel('head x fwd (mm)', fontsize=8, labelpad=1)
        ax.set_ylabel('head z up (mm)', fontsize=8, labelpad=1)
        ax.tick_params(labelsize=7)
        ax.set_title('head centre vs its r-sphere (linkage plane)', fontsize=8, pad=3)
        ax.grid(True, lw=0.3, alpha=0.5)

    def update(self, index: int) -> None:
        """Show the trace up to frame ``index`` and the current point."""
        trace = self.points_mm[: index + 1]
        self._trace.set_data(trace[:, 0], trace[:, 1])
        self._dot.set_data(trace[-1:, 0], trace[-1:, 1])
        deviation = self.deviation_mm[index]
        inside = deviation <= self.radius_mm
        self._dot.set_color('k' if inside else 'tab:red')
        self._text.set_text(f'{deviation:5.1f} mm {"inside" if inside else "OUTSIDE"}')
        self._text.set_color('k' if inside else 'tab:red')

    @property
    def artists(self) -> list[Any]:
        """The artists that change from frame to frame."""
        return [self._trace, self._dot, self._text]


def _timeseries_panels(
    figure: Figure, grid: Any, series: RunSeries, start: float, end: float
) -> list[Line2D]:
    cursors: list[Line2D] = []
    axes: list[Any] = []
    for row, panel in enumerate((draw_vehicle_force, draw_tilt, draw_yaw)):
        ax = figure.add_subplot(grid[row, 1], sharex=axes[0] if axes else None)
        panel(ax, series)
        ax.set_xlim(start, max(end, start + 1e-3))
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.tick_params(labelsize=7)
        ax.yaxis.label.set_fontsize(8)
        if row < 2:
            ax.tick_params(labelbottom=False)
        cursors.append(ax.axvline(start, color='tab:red', lw=1.0))
        axes.append(ax)
    axes[-1].set_xlabel('time (s)', fontsize=8)
    return cursors


def render_frames(
    series: RunSeries,
    options: AnimationOptions,
    sink: Callable[[NDArray[np.uint8]], None],
    *,
    title: str = '',
    progress: Progress | None = None,
) -> int:
    """Draw every frame and hand it to ``sink`` as an (h, w, 3) uint8 array; returns count."""
    first, last = series.time_span()
    start = max(options.start_s, first)
    joints = series.tables['joint_states']
    end = float(joints.time_s[-1]) if len(joints) else last
    if options.duration_s is not None:
        end = min(end, start + options.duration_s)
    times = frame_times(start, end, options.fps)
    if times.size == 0:
        raise ValueError(f'nothing to animate between {start:.3f} s and {end:.3f} s')
    yaw, crank = interpolate_joints(series, times)

    width, height = FRAME_SIZE_PX
    figure = Figure(figsize=(width / _DPI, height / _DPI), dpi=_DPI)
    canvas = FigureCanvasAgg(figure)
    grid = figure.add_gridspec(
        4,
        2,
        width_ratios=(1.25, 1.0),
        height_ratios=(1, 1, 1, 1.5),
        left=0.0,
        right=0.985,
        top=0.93,
        bottom=0.07,
        wspace=0.18,
        hspace=0.5,
    )
    ax3d = figure.add_subplot(grid[:, 0], projection='3d', computed_zorder=False)
    scene = PlatformScene(ax3d, series, yaw, crank, times, options.envelope_every_s)
    cursors = _timeseries_panels(figure, grid, series, start, end)
    close_up = HeadCloseUp(figure.add_subplot(grid[3, 1]), series, crank)
    heading = figure.suptitle('', fontsize=11, x=0.02, ha='left')
    label = title or 'spheroplat run'
    # Draw what never changes once; each frame restores it and draws the moving parts.
    moving: list[Any] = [ax3d, *cursors, *close_up.artists, heading]
    for artist in moving:
        artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(figure.bbox)

    for index, t in enumerate(times):
        scene.update(index, float(yaw[index]), float(crank[index]))
        close_up.update(index)
        for cursor in cursors:
            cursor.set_xdata([t, t])
        tilt = math.degrees(float(series.kinematics.tilt(crank[index])))
        heading.set_text(
            f'{label}    t = {t:6.2f} s    yaw ψ = {math.degrees(yaw[index]):+6.1f}°'
            f'    crank = {math.degrees(crank[index]):+6.1f}°    tilt θ = {tilt:+5.1f}°'
        )
        canvas.restore_region(background)
        for artist in moving:
            figure.draw_artist(artist)
        frame = np.asarray(canvas.buffer_rgba())[:, :, :3]
        sink(np.ascontiguousarray(frame))
        if progress is not None:
            progress(index + 1, times.size)
    return int(times.size)


def _ffmpeg() -> str:
    import imageio_ffmpeg

    return str(imageio_ffmpeg.get_ffmpeg_exe())


def mp4_to_gif(mp4: Path, gif: Path, every: int, width_px: int, fps: float) -> None:
    """Convert the MP4 to a GIF keeping every ``every``-th frame, ``width_px`` wide."""
    keep = f"select='not(mod(n\\,{every}))',setpts=N/({fps / every:.6f}*TB)"
    scale = f'scale={width_px}:-2:flags=lanczos'
    palette = gif.with_suffix('.palette.png')
    base = [_ffmpeg(), '-hide_banner', '-loglevel', 'error', '-y', '-i', str(mp4)]
    try:
        subprocess.run(
            [
                *base,
                '-vf',
                f'{keep},{scale},palettegen=stats_mode=diff',
                '-frames:v',
                '1',
                '-update',
                '1',
                str(palette),
            ],
            check=True,
        )
        subprocess.run(
            [
                *base,
                '-i',
                str(palette),
                '-lavfi',
                f'{keep},{scale}[v];[v][1:v]paletteuse=dither=bayer:bayer_scale=4',
                '-r',
                f'{fps / every:.6f}',
                '-loop',
                '0',
                str(gif),
            ],
            check=True,
        )
    finally:
        palette.unlink(missing_ok=True)


def animate_run(
    series: RunSeries,
    mp4: Path | None,
    gif: Path | None,
    options: AnimationOptions | None = None,
    *,
    title: str = '',
    progress: Progress | None = None,
) -> AnimationResult:
    """Render ``series`` to ``mp4`` (H.264) and, from it, ``gif``; either may be None."""
    import imageio.v2 as imageio

    options = options or AnimationOptions()
    started = time.perf_counter()
    target = mp4 if mp4 is not None else (gif.with_suffix('.tmp.mp4') if gif else None)
    if target is None:
        raise ValueError('animate_run needs an MP4 or a GIF path')
    writer = imageio.get_writer(
        target,
        fps=options.fps,
        codec='libx264',
        quality=7,
        pixelformat='yuv420p',
        macro_block_size=16,
        ffmpeg_log_level='error',
    )
    try:
        frames = render_frames(series, options, writer.append_data, title=title, progress=progress)
    finally:
        writer.close()
    gif_frames = 0
    if gif is not None:
        mp4_to_gif(target, gif, options.gif_every, options.gif_width_px, options.fps)
        gif_frames = gif_frame_count(frames, options.gif_every)
        if mp4 is None:
            target.unlink(missing_ok=True)
    return AnimationResult(
        mp4, gif, frames, gif_frames, options.fps, time.perf_counter() - started
    )

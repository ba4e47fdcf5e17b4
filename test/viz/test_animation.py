"""The animation renders a small synthesised run to MP4 and GIF that read back."""

import imageio.v2 as imageio
import numpy as np
import pytest
from synthetic_run import write_synthetic_run

from spheroplat_ros.cli.main import main
from spheroplat_ros.core.runs.run_folder import RunFolder
from spheroplat_ros.viz.animation import (
    FRAME_SIZE_PX,
    AnimationOptions,
    animate_run,
    frame_times,
    gif_frame_count,
)
from spheroplat_ros.viz.run_plot import RunSeries, plot_run


def _mp4_frames(path) -> list[np.ndarray]:
    # The ffmpeg reader's len() is inf: iterate instead of list().
    with imageio.get_reader(path) as reader:
        return [frame for frame in reader]  # noqa: C416


@pytest.fixture(scope='module')
def tiny_run(tmp_path_factory):
    return write_synthetic_run(tmp_path_factory.mktemp('tiny') / 'run', duration_s=1.0)


def test_frame_times_cover_the_span_at_the_frame_rate():
    times = frame_times(0.0, 1.0, 8.0)
    assert times.size == 9 and times[-1] == pytest.approx(1.0)
    assert frame_times(0.5, 0.4, 8.0).size == 0
    assert gif_frame_count(9, 2) == 5 and gif_frame_count(8, 2) == 4


def test_mp4_and_gif_have_the_expected_frames(tiny_run, tmp_path):
    series = RunSeries.from_folder(tiny_run)
    done = []
    result = animate_run(
        series,
        tmp_path / 'a.mp4',
        tmp_path / 'a.gif',
        AnimationOptions(fps=8.0, gif_every=2, gif_width_px=320),
        progress=lambda i, n: done.append((i, n)),
    )
    assert result.frames == 9 and result.gif_frames == 5
    assert done[-1] == (9, 9)
    video = _mp4_frames(tmp_path / 'a.mp4')
    width, height = FRAME_SIZE_PX
    assert len(video) == 9
    assert video[0].shape == (height, width, 3)
    # Not blank, and the platform moves between frames.
    assert video[0].std() > 20
    moved = np.abs(video[0].astype(int) - video[4].astype(int)).max(axis=2) > 40
    assert moved.sum() > 2000
    gif = imageio.mimread(tmp_path / 'a.gif')
    assert len(gif) == 5
    assert gif[0].shape[1] == 320


def test_the_cli_renders_into_the_run_folder(tiny_run, capsys):
    assert (
        main(['animate', str(tiny_run.path), '--fps', '6', '--duration', '0.5', '--no-gif']) == 0
    )
    assert 'animation:' in capsys.readouterr().out
    assert len(_mp4_frames(tiny_run.file('animation.mp4'))) == 4
    assert not tiny_run.has('animation.gif')


def test_the_cli_says_why_when_the_folder_is_missing(tmp_path, capsys):
    assert main(['animate', str(tmp_path / 'absent')]) == 1
    assert 'no run folder' in capsys.readouterr().out


def test_the_run_plot_is_written(tiny_run, tmp_path):
    out = plot_run(RunSeries.from_folder(tiny_run), tmp_path / 'plot.png')
    image = imageio.imread(out)
    assert image.shape[0] > 500 and image.shape[1] > 500


def test_a_run_without_joint_states_animates_its_setpoints(tmp_path):
    folder = write_synthetic_run(tmp_path / 'run', duration_s=0.5)
    folder.table_path('joint_states').unlink()
    result = animate_run(
        RunSeries.from_folder(RunFolder(folder.path)),
        tmp_path / 'b.mp4',
        None,
        AnimationOptions(fps=4.0),
    )
    assert result.frames == 3 and result.gif is None

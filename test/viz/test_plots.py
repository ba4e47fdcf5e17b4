"""The evaluation, synthesis and floors plots render to PNGs of the size they are drawn at."""

import numpy as np
from PIL import Image

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.motion.synthesis import Requirements, synthesise
from spheroplat_ros.core.runs.evaluation import evaluate
from spheroplat_ros.core.runs.manoeuvres import braking_stop
from spheroplat_ros.viz.bound_plot import plot_floors
from spheroplat_ros.viz.evaluation_plot import plot_evaluation
from spheroplat_ros.viz.synthesis_plot import plot_synthesis

PARAMS = load_parameters()


def _image(path):
    assert path.read_bytes()[:4] == b'\x89PNG'
    with Image.open(path) as image:
        pixels = np.asarray(image.convert('L'))
    assert pixels.std() > 10.0  # drawn on, not a blank page
    return image.size


def test_the_evaluation_plot_renders(tmp_path):
    png = plot_evaluation(evaluate(PARAMS, braking_stop()), tmp_path / 'plots' / 'braking.png')
    assert png == tmp_path / 'plots' / 'braking.png'
    assert _image(png) == (990, 1170)  # 11 x 13 in at 90 dpi


def test_the_synthesis_plot_renders(tmp_path):
    png = plot_synthesis(synthesise(Requirements(), ('below',)), tmp_path / 'synth.png')
    assert _image(png) == (1870, 715)  # 17 x 6.5 in at 110 dpi


def test_the_floors_plot_renders(tmp_path):
    png = plot_floors(PARAMS, tmp_path / 'floors.png')
    assert _image(png) == (1080, 675)  # 12 x 7.5 in at 90 dpi

"""Tests of the figure helpers (Fig. 3.4)."""

from __future__ import annotations

import numpy as np

from gptally.cli import main
from gptally.plots import danger_score_figure, danger_score_grid


def test_grid_matches_the_safety_index_conventions():
    distances, speeds, ds = danger_score_grid(1.0, resolution=41)
    assert ds.shape == (speeds.size, distances.size) == (41, 41)
    assert ((ds >= 0) & (ds <= 1)).all()
    far, near = -1, 8  # distance columns: 1.0 m and 0.2 m
    closing, separating = -1, 0  # speed rows: +1 m/s and -1 m/s
    assert ds[closing, near] > ds[separating, near]
    assert ds[20, near] > ds[20, far]  # zero speed: close is more dangerous than far


def test_original_grid_is_clipped_to_unit_interval():
    _, _, ds = danger_score_grid(None, resolution=21)
    assert ds.max() <= 1.0


def test_figure_is_saved(tmp_path):
    path = tmp_path / "fig34.png"
    fig = danger_score_figure(path)
    assert path.stat().st_size > 10_000
    assert len(fig.axes) == 5  # four panels and the colour bar
    assert np.isfinite(fig.axes[0].collections[0].get_array()).all()


def test_cli_figure(tmp_path, capsys):
    out = tmp_path / "f.png"
    assert main(["figure", "3.4", "--out", str(out)]) == 0
    assert out.exists()

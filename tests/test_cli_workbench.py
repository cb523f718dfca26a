"""The workbench commands: sweep, path (with its animation), examples; and the figures they draw."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest
from PIL import Image

import jaxstrip as js
from jaxstrip import examples
from jaxstrip.cli import main


def _planar_toml(tmp_path):
    path = tmp_path / "planar.toml"
    js.save_scene(examples.planar(), path)
    return path


def test_sweep_command_writes_a_table_and_a_plot(tmp_path, capsys):
    scene = _planar_toml(tmp_path)
    out, fig = tmp_path / "w.csv", tmp_path / "w.png"
    rc = main(["sweep", str(scene), "--width", "0.05:0.2:4", "--out", str(out), "--plot", str(fig)])
    assert rc == 0, capsys.readouterr().err
    with open(out) as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["width"]) for r in rows] == pytest.approx([0.05, 0.1, 0.15, 0.2])
    assert all(r["converged"] == "True" for r in rows)
    # planar elastica: E = B / L * e with B = D b, so the energy is proportional to the width
    E = np.array([float(r["energy"]) for r in rows])
    np.testing.assert_allclose(E / np.array([0.05, 0.1, 0.15, 0.2]), E[0] / 0.05, rtol=1e-9)
    assert Image.open(fig).size[0] > 100


def test_sweep_command_passes_continuation(tmp_path, capsys, monkeypatch):
    """--continuation reaches js.sweep (its solves are tested in tests/test_sweep_path.py)."""
    import jaxstrip._sweep as sweep_module

    seen = {}
    real = sweep_module.sweep

    def spy(scene, **kw):
        seen.update(kw)
        kw["continuation"] = False  # the planar reduction's batch: no full-model compilation here
        return real(scene, **kw)

    monkeypatch.setattr(sweep_module, "sweep", spy)
    scene = _planar_toml(tmp_path)
    out = tmp_path / "w.csv"
    for flag, want in (([], False), (["--continuation"], True)):
        assert main(["sweep", str(scene), "--width", "0.05:0.2:2", "--out", str(out), *flag]) == 0, capsys.readouterr().err
        assert seen["continuation"] is want


@pytest.mark.parametrize("argv, fragment", [
    (["--width", "0.1:0.2"], "START:STOP:COUNT"),
    (["--width", "0.1:0.2:x"], "integer count"),
    (["--width", "0.1:-0.2:3"], "sweep member 1: strip width must be positive"),
])
def test_sweep_command_bad_input(argv, fragment, tmp_path, capsys):
    scene = _planar_toml(tmp_path)
    out = tmp_path / "w.csv"
    assert main(["sweep", str(scene), *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert not out.exists()


def test_path_command_with_animation(tmp_path, capsys):
    scene = _planar_toml(tmp_path)
    out, gif = tmp_path / "p.json", tmp_path / "p.gif"
    rc = main(["path", str(scene), "--end-position", "0.6", "0", "0.05", "--end-rotation", "0", "-0.1", "0",
               "--steps", "3", "--out", str(out), "--animate", str(gif)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "3/3" in captured.err  # the progress bar
    doc = json.load(open(out))
    assert doc["completed"] and len(doc["steps"]) == 3 and doc["events"] == []
    np.testing.assert_allclose(doc["steps"][-1]["end_position"], [0.6, 0.0, 0.05], atol=1e-12)
    with Image.open(gif) as im:
        assert im.n_frames == 3 and im.size[0] > 100


def test_path_command_bad_input(tmp_path, capsys):
    scene = _planar_toml(tmp_path)
    assert main(["path", str(scene), "--end-position", "0.6", "0", "0", "--steps", "0", "--out", str(tmp_path / "p.json")]) == 2
    assert "--steps must be at least 1" in capsys.readouterr().err
    assert main(["path", str(scene), "--end-position", "3", "0", "0", "--steps", "2", "--out", str(tmp_path / "p.json")]) == 2
    assert "end pose 0: clamps are" in capsys.readouterr().err
    assert main(["path", str(scene), "--end-position", "0.6", "0", "0", "--steps", "2", "--out", str(tmp_path / "p.json"),
                 "--animate", str(tmp_path / "a.mp4")]) == 2
    assert ".gif" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["planar.toml"]


def test_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for cmd in ("solve", "sweep", "path", "examples", "exit codes"):
        assert cmd in text


def test_examples_command_draws_the_three_examples(tmp_path, capsys):
    """``jaxstrip examples`` solves and draws all three; the planar picture shows the branch below
    the chord (the drawn surface's lowest point is below the clamps' height)."""
    assert main(["examples", "--out", str(tmp_path)]) == 0, capsys.readouterr().err
    for name in ("planar", "spatial", "curved"):
        with Image.open(tmp_path / "figures" / f"example_{name}.png") as im:
            assert im.size[0] > 300
            arr = np.asarray(im.convert("L"))
            assert arr.std() > 10  # not blank
    assert "| planar | yes |" in (tmp_path / "results.md").read_text()


def test_planar_figure_shows_the_branch_below_the_chord(planar_solution):
    """The planar example's figure draws the surface below the chord (z < 0 between the clamps)
    with the clamp frames; checked on the drawn geometry, not just the data."""
    fig = js.plot_solution(planar_solution)
    ax = fig.axes[0]
    X = ax.jaxstrip_surface
    assert X.shape[1] >= 2 and X[:, :, 2].min() < -0.05 and X[:, :, 2].max() < 0.3
    surf = [c for c in ax.collections if c.get_gid() == "jaxstrip-surface"]
    assert len(surf) == 1
    assert len(ax.get_legend().get_texts()) == 3  # tangent, width direction, normal

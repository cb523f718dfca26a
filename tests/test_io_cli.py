"""Scene files, RESULT.json, figures and the command line.

Only three solves run here (one through the CLI, the same scene again in-process for the figure
check, and one with an unattainable tolerance, shared by the two failed-solve tests), all with the default Discretisation and Model so
that they share one compiled solver.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxstrip as js
from jaxstrip.cli import main

ROOT = Path(__file__).resolve().parents[1]

PLANAR = """\
[strip]
length = 1.0
width = 0.1
thickness = 0.001
youngs_modulus = 1.2e4
poisson_ratio = 0.0

[start]
position = [0.0, 0.0, 0.0]
tangent = [1.0, 0.0, 0.0]
width_direction = [0.0, 1.0, 0.0]

[end]
position = [0.7, 0.0, 0.0]
tangent = [0.70710678118654757, 0.0, 0.70710678118654757]
width_direction = [0.0, 1.0, 0.0]
"""

RESULT_KEYS = {"energy", "converged", "reason", "method", "iterations", "solve_time_s",
               "max_constraint_violation", "hessian_condition", "samples", "reactions", "stats"}


def planar_scene():
    return js.Scene(
        js.Strip(1.0, 0.1, 0.001, 1.2e4, 0.0),
        js.Clamp([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        js.Clamp([0.7, 0.0, 0.0], [0.70710678118654757, 0.0, 0.70710678118654757], [0.0, 1.0, 0.0]),
    )


def energy_scale(scene):
    s = scene.strip
    return float(s.youngs_modulus * s.thickness**3 / 12.0 * s.width / s.length)


def scene_leaves(scene):
    return {
        "strip": [float(getattr(scene.strip, k)) for k in
                  ("length", "width", "thickness", "youngs_modulus", "poisson_ratio", "reference_curvature")],
        "start": [np.asarray(getattr(scene.start, k)).tolist() for k in ("position", "tangent", "width_direction")],
        "end": [np.asarray(getattr(scene.end, k)).tolist() for k in ("position", "tangent", "width_direction")],
    }


# ------------------------------------------------------------------------------------ scene files


def test_toml_round_trip(tmp_path):
    scene = js.Scene(
        js.Strip(0.3, 0.01, 1e-4, 2.1e11, 0.3, reference_curvature=1.0 / 3.0),
        js.Clamp([0.1, -0.2, 1e-17], [0.0, 0.6, 0.8], [1.0, 0.0, 0.0]),
        js.Clamp([0.2, 0.05, 0.1], [0.70710678118654757, 0.0, 0.70710678118654757], [0.0, 1.0, 0.0]),
    )
    options = {"method": "lbfgs", "tol": 1e-9, "constraints": "penalty",
               "discretisation": js.Discretisation(20, 5, 6),
               "model": js.Model(width_term="sadowsky", clamp_ruling="free")}
    path = tmp_path / "scene.toml"
    js.save_scene(scene, path, options)
    loaded, loaded_options = js.load_scene(path)
    assert scene_leaves(loaded) == scene_leaves(scene)  # bit-exact floats
    assert loaded_options == options
    assert [p.name for p in tmp_path.iterdir()] == ["scene.toml"]  # no temporary file left

    # Every field of a Discretisation and a Model: graded, kinked and extra knots, the ribbon model.
    options = {"discretisation": js.Discretisation(30, 5, 6, test_degree=4, grading=0.3, kinks=(0.4,), jumps=(0.7,),
                                                   extra_knots=(0.2, 0.25)),
               "model": js.Model(width_term="sadowsky", formulation="ribbon")}
    js.save_scene(scene, path, options)
    assert js.load_scene(path)[1] == options
    text = path.read_text().replace("extra_knots = [0.2, 0.25]", 'extra_knots = [0.2, "x"]')
    path.write_text(text)
    with pytest.raises(js.InvalidSceneError, match=r"scene.toml: \[solver\] extra_knots must be a number, got 'x'$"):
        js.load_scene(path)

    # Without options nothing is added, and the file needs no [solver] / [model].
    js.save_scene(scene, path)
    assert js.load_scene(path)[1] == {}
    assert "[solver]" not in path.read_text()


def test_load_scene_options(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(PLANAR + '\n[solver]\nn_control = 20\ntolerance = 1e-8\n\n[model]\nwidth_term = "sadowsky"\n')
    scene, options = js.load_scene(path)
    assert options == {"tol": 1e-8, "discretisation": js.Discretisation(n_control=20),
                       "model": js.Model(width_term="sadowsky")}
    assert scene_leaves(scene) == scene_leaves(planar_scene())


def _replace(old, new):
    assert old in PLANAR
    return PLANAR.replace(old, new, 1)


BAD_SCENES = {
    "unknown_key": (_replace("poisson_ratio = 0.0", "poisson_ratio = 0.0\nlenght = 1.0"),
                    ["'lenght'", "[strip]", "allowed keys", "reference_curvature"]),
    "unknown_table": (PLANAR + "\n[solverr]\nmethod = 'newton'\n", ["[solverr]", "allowed tables", "solver"]),
    "unknown_solver_key": (PLANAR + "\n[solver]\nmax_steps = 3\n", ["'max_steps'", "[solver]", "n_gauss"]),
    "malformed": (_replace("width = 0.1", "width = 0.1 0.2"), ["malformed TOML", "line 3", "column"]),
    "missing_key": (_replace("thickness = 0.001\n", ""), ["missing required key", "'thickness'"]),
    "missing_table": (PLANAR.split("[end]")[0], ["[end]"]),
    "negative_length": (_replace("length = 1.0", "length = -1.0"), ["length", "positive"]),
    "poisson_0.7": (_replace("poisson_ratio = 0.0", "poisson_ratio = 0.7"), ["poisson_ratio", "0.7"]),
    "nan": (_replace("width = 0.1", "width = nan"), ["width", "finite"]),
    "string_number": (_replace("width = 0.1", 'width = "0.1"'), ["[strip] width must be a number"]),
    "zero_tangent": (_replace("tangent = [1.0, 0.0, 0.0]", "tangent = [0.0, 0.0, 0.0]"),
                     ["[start]", "tangent", "zero length"]),
    "short_vector": (_replace("position = [0.7, 0.0, 0.0]", "position = [0.7, 0.0]"),
                     ["[end] position must be a list of 3 numbers"]),
    "not_orthogonal": (_replace("width_direction = [0.0, 1.0, 0.0]", "width_direction = [0.1, 1.0, 0.0]"),
                       ["[start]", "not orthogonal"]),
    "too_far": (_replace("position = [0.7, 0.0, 0.0]", "position = [1.5, 0.0, 0.0]"),
                ["apart", "only 1 long"]),
    "bad_method": (PLANAR + '\n[solver]\nmethod = "gradient"\n', ["method", "newton", "lbfgs"]),
    "bad_model": (PLANAR + '\n[model]\nwidth_term = "kirchhoff"\n', ["[model]", "width_term"]),
}


@pytest.mark.parametrize("name", sorted(BAD_SCENES))
def test_bad_scene_exits_2(name, tmp_path, capsys):
    text, fragments = BAD_SCENES[name]
    scene = tmp_path / "scene.toml"
    scene.write_text(text)
    out = tmp_path / "RESULT.json"
    fig = tmp_path / "fig.png"
    code = main(["solve", str(scene), "--out", str(out), "--plot", str(fig)])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("error: ")
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]  # nothing written


@pytest.mark.parametrize("argv_tail, fragment", [
    (["--samples", "50"], "--samples must be at least 101"),
    (["--plot", "FIG.xyz"], "unknown image format"),
    (["--method", "bfgs"], "invalid choice"),
])
def test_bad_arguments_exit_2(argv_tail, fragment, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("scene.toml").write_text(PLANAR)
    code = main(["solve", "scene.toml", "--out", "RESULT.json", *argv_tail])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("error: ") and fragment in err
    assert sorted(os.listdir()) == ["scene.toml"]


def test_missing_file_and_directory(tmp_path, capsys):
    code = main(["solve", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and "not found" in err and len(err.splitlines()) == 1
    (tmp_path / "s.toml").write_text(PLANAR)
    code = main(["solve", str(tmp_path / "s.toml"), "--out", str(tmp_path / "no_dir" / "r.json")])
    err = capsys.readouterr().err
    assert code == 2 and "does not exist" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_bad_input_subprocess_has_no_traceback(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(_replace("poisson_ratio = 0.0", "poisson_ratio = 0.7"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "jaxstrip.cli", "solve", str(scene), "--out",
                           str(tmp_path / "RESULT.json")], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.splitlines() == [proc.stderr.strip()] and proc.stderr.startswith("error: ")
    assert "poisson_ratio" in proc.stderr
    assert not (tmp_path / "RESULT.json").exists()


def test_help_shows_example_and_exit_codes(capsys):
    assert main(["solve", "--help"]) == 0
    out = capsys.readouterr().out
    assert "jaxstrip solve planar.toml --out RESULT.json" in out
    assert "exit codes" in out and "3  a solve did not converge" in out


# ------------------------------------------------------------------------------------ real solves


def test_cli_solve_planar(tmp_path, capsys):
    scene_path = tmp_path / "planar.toml"
    scene_path.write_text(PLANAR)
    out = tmp_path / "RESULT.json"
    fig = tmp_path / "strip.png"
    code = main(["solve", str(scene_path), "--out", str(out), "--plot", str(fig)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "converged" in captured.out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["RESULT.json", "planar.toml", "strip.png"]

    doc = json.loads(out.read_text())  # strict JSON: no NaN / Infinity
    assert RESULT_KEYS <= set(doc)
    assert doc["converged"] is True and doc["reason"] == "converged" and doc["method"] == "newton"
    scene = planar_scene()
    assert abs(doc["energy"] / energy_scale(scene) - 8.0264) < 1e-4
    s = np.asarray(doc["samples"]["s"])
    x = np.asarray(doc["samples"]["position"])
    d = np.asarray(doc["samples"]["director"])
    assert len(s) >= 101 and x.shape == (len(s), 3) and d.shape == (len(s), 3)
    np.testing.assert_allclose(np.diff(s), 1.0 / (len(s) - 1), rtol=1e-9)  # uniform in arc length
    np.testing.assert_allclose(x[0], [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(x[-1], [0.7, 0, 0], atol=1e-8)
    assert x[:, 2].min() < -0.2
    for end in ("start", "end"):
        for k in ("force", "moment"):
            assert len(doc["reactions"][end][k]) == 3
    f0 = np.asarray(doc["reactions"]["start"]["force"])
    f1 = np.asarray(doc["reactions"]["end"]["force"])
    np.testing.assert_allclose(f0 + f1, 0.0, atol=1e-9 * np.abs(f0).max())  # no external load
    for k, v in doc["stats"].items():
        assert v is None or isinstance(v, (bool, int, float, str)), (k, v)
    for k in ("iterations", "solve_time_s", "max_constraint_violation", "hessian_condition"):
        assert isinstance(doc[k], (int, float)) and math.isfinite(doc[k]), k
    assert doc["max_constraint_violation"] < 1e-8

    back = js.read_result(out)
    assert back["samples"]["position"].shape == (len(s), 3)
    assert isinstance(back["reactions"]["end"]["moment"], np.ndarray)

    assert fig.stat().st_size > 10_000
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # The figure the CLI draws, checked on its data: the branch bulges below the chord (z = 0).
    sol = js.solve(scene)
    figure = js.plot_solution(sol)
    ax = figure.axes[0]
    surface = ax.jaxstrip_surface
    assert surface.shape == (201, 9, 3)
    assert surface[..., 2].min() < -0.2 * 1.0
    assert ax.get_zlim()[0] < -0.2
    box = np.asarray(ax.get_box_aspect())
    ranges = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    np.testing.assert_allclose(box / box.max(), ranges / ranges.max(), rtol=1e-6)  # true aspect
    assert any(c.get_gid() == "jaxstrip-surface" for c in ax.collections)
    assert len(figure.axes) == 2  # the 3D axes and its colorbar
    assert "energy density" in figure.axes[1].get_ylabel()

    fields_png = tmp_path / "fields.png"
    js.plot_fields(sol, fields_png)
    pair_png = tmp_path / "pair.png"
    js.plot_solutions([sol, sol], pair_png, color_by="kappa_n", titles=["a", "b"])
    assert fields_png.stat().st_size > 0 and pair_png.stat().st_size > 0
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.fixture(scope="module")
def failed_solution():
    """A real solve that cannot converge: the tolerance is below round-off."""
    sol = js.solve(planar_scene(), tol=1e-30, throw=False)
    assert sol.converged is False
    assert sol.reason != "converged"
    return sol


def test_failed_solve_result_has_nulls(failed_solution, tmp_path):
    sol = failed_solution
    path = tmp_path / "RESULT.json"
    js.write_result(sol, path)
    doc = json.loads(path.read_text())
    assert RESULT_KEYS <= set(doc)
    assert doc["converged"] is False
    assert doc["reason"] == sol.reason and doc["reason"]
    assert doc["energy"] is None and doc["samples"] is None and doc["reactions"] is None
    assert doc["stats"]["converged"] is False
    back = js.read_result(path)
    assert back["samples"] is None and back["converged"] is False
    with pytest.raises(js.SolveError):
        js.plot_solution(sol)


def test_cli_not_converged_exits_3(failed_solution, tmp_path, capsys, monkeypatch):
    import jaxstrip._solve

    calls = []

    def fake_solve(scene, **kwargs):  # the CLI's options reach solve; the solve itself fails
        calls.append(kwargs)
        return failed_solution

    monkeypatch.setattr(jaxstrip._solve, "solve", fake_solve)
    scene = tmp_path / "scene.toml"
    scene.write_text(PLANAR + "\n[solver]\ntolerance = 1e-30\n")
    out, fig = tmp_path / "RESULT.json", tmp_path / "fig.png"
    code = main(["solve", str(scene), "--out", str(out), "--plot", str(fig), "--method", "lbfgs"])
    err = capsys.readouterr().err
    assert code == 3
    assert calls == [{"throw": False, "tol": 1e-30, "method": "lbfgs"}]
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and failed_solution.reason in err
    doc = json.loads(out.read_text())
    assert doc["converged"] is False and doc["reason"] == failed_solution.reason
    assert doc["energy"] is None and doc["samples"] is None and doc["reactions"] is None
    assert not fig.exists()

"""Start-up: ``import jaxstrip`` and the command line's help and argument errors do not load JAX,
float64 is on whichever of jaxstrip and JAX is imported first, and the persistent compilation
cache (``js.enable_compilation_cache``, on by default in the command line) stores and reuses
executables across processes."""

import os
import subprocess
import sys

import pytest

import jaxstrip as js


def _python(code, *args, env=None, cwd=None):
    """Run ``code`` in a fresh Python with the environment of a new shell (none of the JAX and
    XLA variables that this test session sets)."""
    full = dict(os.environ)
    for k in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "JAX_ENABLE_X64",
              "JAXSTRIP_COMPILATION_CACHE", "TF_CPP_MIN_LOG_LEVEL"):
        full.pop(k, None)
    full.update(env or {})
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=full, cwd=cwd)


def test_import_does_not_load_jax_and_float64_either_order():
    res = _python("import sys, jaxstrip as js; assert 'jax' not in sys.modules, 'jax loaded'\n"
                  "import jax.numpy as jnp; assert jnp.array(1.0).dtype == jnp.float64\n"
                  "assert js.Scene.__module__ == 'jaxstrip._scene'; print('ok')")
    assert res.stdout.strip() == "ok", res.stderr
    res = _python("import jax, jax.numpy as jnp\nimport jaxstrip as js\n"
                  "assert jnp.array(1.0).dtype == jnp.float64; print(js.__version__)")
    assert res.stdout.strip() == js.__version__, res.stderr


def test_public_names_resolve():
    for name in js.__all__:
        assert getattr(js, name) is not None, name
    assert set(js.__all__) <= set(dir(js))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        js.nope  # noqa: B018


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["solve"], ["solve", "missing.toml", "--out", "r.json"],
                                  ["sweep", "s.toml", "--width", "1:2", "--out", "w.csv"]])
def test_cli_answers_without_loading_jax(argv, tmp_path):
    code = ("import sys\nfrom jaxstrip.cli import main\nrc = main(%r)\n"
            "assert 'jax' not in sys.modules, 'jax loaded'\nprint('rc', rc)" % (argv,))
    res = _python(code, cwd=tmp_path)
    assert res.stdout.strip().splitlines()[-1] == ("rc 0" if argv[0].startswith("--") else "rc 2"), res.stderr
    if argv == ["--version"]:
        assert res.stdout.startswith(f"jaxstrip {js.__version__}")


def test_malformed_toml_is_reported_without_jax(tmp_path):
    (tmp_path / "bad.toml").write_text("[strip]\nlength = \n")
    code = ("import sys\nfrom jaxstrip.cli import main\nrc = main(['solve', 'bad.toml', '--out', 'r.json'])\n"
            "assert 'jax' not in sys.modules\nprint('rc', rc)")
    res = _python(code, cwd=tmp_path)
    assert res.stdout.strip() == "rc 2", res.stderr
    assert res.stderr.count("\n") == 1 and "malformed TOML" in res.stderr
    assert not (tmp_path / "r.json").exists()


_CACHED = ("import logging, sys, jaxstrip as js\nfolder = js.enable_compilation_cache(sys.argv[1], min_compile_time_s=0.0)\n"
           "import jax, jax.numpy as jnp\n"
           "logging.basicConfig(stream=sys.stderr)\nlogging.getLogger('jax._src.compiler').setLevel(logging.DEBUG)\n"
           "f = jax.jit(lambda x: jnp.sin(x) @ jnp.cos(x).T + 0.125)\n"
           "print(float(f(jnp.ones((7, 7))).sum()))")


def test_compilation_cache_is_written_and_reused(tmp_path):
    folder = tmp_path / "cache"
    first = _python(_CACHED, str(folder))
    assert first.returncode == 0, first.stderr
    entries = {p.name for p in folder.iterdir() if p.is_file()}
    assert entries, "nothing stored"
    second = _python(_CACHED, str(folder))
    assert second.returncode == 0 and second.stdout == first.stdout
    # The second process loaded what the first stored (JAX's log says so), and quietly.
    assert "Persistent compilation cache hit" not in first.stderr
    assert "Persistent compilation cache hit" in second.stderr
    assert {p.name for p in folder.iterdir() if p.is_file()} == entries
    assert "cpu_aot_loader" not in second.stderr


def test_compilation_cache_bad_folder_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="cannot create the compilation cache folder") as e:
        js.enable_compilation_cache(blocker / "sub")
    assert "\n" not in str(e.value)


def test_cli_cache_folder_from_environment(tmp_path, monkeypatch):
    (tmp_path / "blocker").write_text("")
    env = {"JAXSTRIP_COMPILATION_CACHE": str(tmp_path / "blocker" / "sub")}
    code = "from jaxstrip.cli import main\nprint('rc', main(['examples', '--out', 'missing-dir']))"
    res = _python(code, env=env, cwd=tmp_path)
    assert res.stdout.strip() == "rc 2"
    assert "compilation cache folder" in res.stderr and "JAXSTRIP_COMPILATION_CACHE=off" in res.stderr
    res = _python(code, env={"JAXSTRIP_COMPILATION_CACHE": "off"}, cwd=tmp_path)
    assert res.stdout.strip() == "rc 2" and "output directory missing-dir does not exist" in res.stderr


def test_solve_programs_are_stored_and_read_back_instead_of_traced(tmp_path, monkeypatch):
    """Where the persistent compilation cache is on, a keyed pair of programs (``jit_chain(...,
    key=)``: the solve's loop and end; ``jit(..., key=)``: one program) is exported on its first
    call, one file per program, and
    a chain with the same key in a later process reads the files instead of tracing: here a new
    chain whose Python functions compute something else on purpose returns the stored programs'
    results.  A file that cannot be read, or holds a program that does not fit, is ignored and
    replaced; without a key nothing is stored."""
    import jax.numpy as jnp
    import numpy as np

    from jaxstrip import _compile

    store = _compile._ProgramStore(tmp_path / "programs")
    monkeypatch.setattr(_compile, "_store", lambda: store)

    def first(x, y):
        return jnp.sin(x) * y, {"sum": jnp.sum(x), "none": None}

    def second(out, x, y):
        return out[0] + out[1]["sum"] + y

    x, y = jnp.linspace(0.0, 1.0, 5), jnp.asarray(2.0)
    expected = np.asarray(jnp.sin(x) * y + jnp.sum(x) + y)
    np.testing.assert_allclose(_compile.jit_chain(first, second, key=("test", 1))(x, y), expected, rtol=1e-15)
    files = sorted(store.folder.iterdir())
    assert len(files) == 2 and all(f.suffix == ".jaxstrip-program" for f in files)
    other = _compile.jit_chain(lambda x, y: (0 * x, {"sum": 0 * y, "none": None}), lambda out, x, y: out[0], key=("test", 1))
    np.testing.assert_allclose(other(x, y), expected, rtol=1e-15)  # (read back, not traced)
    for f in files:
        f.write_bytes(b"truncated")
    np.testing.assert_allclose(_compile.jit_chain(first, second, key=("test", 1))(x, y), expected, rtol=1e-15)
    assert sorted(store.folder.iterdir()) == files and all(f.stat().st_size > 100 for f in files)
    # (A readable file that holds another program, which does not fit the inputs: exported anew.)
    a, b = (f.read_bytes() for f in files)
    files[0].write_bytes(b), files[1].write_bytes(a)
    np.testing.assert_allclose(_compile.jit_chain(first, second, key=("test", 1))(x, y), expected, rtol=1e-15)
    _compile.jit_chain(first, second)(x, y + 1.0)
    assert sorted(store.folder.iterdir()) == files
    # A single keyed program (the planar reduction's solve) likewise.
    np.testing.assert_allclose(_compile.jit(lambda x: jnp.cos(x) ** 2, key=("test", 2))(x), np.cos(x) ** 2, rtol=1e-15)
    assert len(list(store.folder.iterdir())) == 3
    np.testing.assert_allclose(_compile.jit(lambda x: x, key=("test", 2))(x), np.cos(x) ** 2, rtol=1e-15)

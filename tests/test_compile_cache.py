"""The command line's persistent compilation cache: where it goes, when it is on, that it is
written, and that an unusable directory does not stop a run."""

import os
import subprocess
import sys

import jax

import mjxrestore.cli as cli
from mjxrestore.compile_cache import default_cache_dir, enable_compilation_cache


def test_cache_directory_follows_the_environment():
    assert default_cache_dir({"MJXRESTORE_JAX_CACHE": "/data/jc", "HOME": "/h"}) == "/data/jc"
    assert default_cache_dir({"MJXRESTORE_JAX_CACHE": "", "HOME": "/h"}) is None
    assert default_cache_dir({"XDG_CACHE_HOME": "/xdg", "HOME": "/h"}) == "/xdg/mjxrestore/jax"
    assert default_cache_dir({"HOME": "/h"}) == "/h/.cache/mjxrestore/jax"


def test_a_directory_already_configured_is_kept(tmp_path):
    before = jax.config.jax_compilation_cache_dir  # the test session's (conftest)
    assert before
    assert enable_compilation_cache(str(tmp_path / "other")) == before
    assert jax.config.jax_compilation_cache_dir == before
    assert not (tmp_path / "other").exists()


def test_compiling_commands_turn_the_cache_on_and_others_do_not(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(cli, "_compile_cache", lambda: calls.append(1))
    missing = str(tmp_path / "missing.txt")
    assert cli.main(["info", missing]) == 2
    assert calls == []
    assert cli.main(["restore", missing, "--out", str(tmp_path / "out")]) == 2
    assert calls == [1]
    assert not (tmp_path / "out").exists()  # the missing input is refused before any output


def _fresh_process(code, cache):
    env = dict(os.environ, MJXRESTORE_JAX_CACHE=cache, JAX_PLATFORMS="cpu")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=120)


def test_a_fresh_process_writes_compiled_programs_to_the_cache(tmp_path):
    cache = tmp_path / "cache"
    code = ("import jax, jax.numpy as jnp\n"
            "from mjxrestore.cli import _compile_cache\n"
            "_compile_cache()\n"
            "print(jax.config.jax_compilation_cache_dir)\n"
            "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0.0)\n"
            "f = jax.jit(lambda x: jnp.sin(x) * 2.0 + x.sum())\n"
            "f(jnp.ones(7)).block_until_ready()\n")
    r = _fresh_process(code, str(cache))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(cache)
    assert any(cache.iterdir()), "no compiled program was stored"


def test_an_unwritable_cache_directory_warns_and_leaves_the_cache_off(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    code = ("import jax\n"
            "from mjxrestore.cli import _compile_cache\n"
            "_compile_cache()\n"
            "print(repr(jax.config.jax_compilation_cache_dir))\n")
    r = _fresh_process(code, str(blocker / "cache"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() in ("None", "''")
    assert "compilation cache off" in r.stderr and "MJXRESTORE_JAX_CACHE" in r.stderr

"""What a user sees: log lines through `logging` (-q / -v on the command line), progress bars
only on a terminal and at INFO, XLA's C++ alarms quiet unless asked for, and no logging set up
by importing the library."""

import io
import logging
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from mjxrestore import pipeline
from mjxrestore.cli import main
from mjxrestore.progress import bar, setup_logging

WALK = "deepmimic/humanoid3d_walk.txt"


def _fresh_python(code: str, **env) -> subprocess.CompletedProcess:
    """`code` in a new interpreter (nothing imported or configured before it), JAX on the CPU."""
    environ = {k: v for k, v in os.environ.items()
               if k not in ("TF_CPP_MIN_LOG_LEVEL", "JAX_LOGGING_LEVEL")}
    environ.update(JAX_PLATFORMS="cpu", **env)
    return subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture
def folder_with_a_licence(motions_dir, tmp_path, monkeypatch):
    """A folder restore-many reads (a clip and a LICENSE.txt it leaves out, saying so at INFO);
    the adaptation itself is stood in for: the command returns at once."""
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(motions_dir / WALK, data / "walk.txt")
    (data / "LICENSE.txt").write_text("licence text, not motion\n")

    def restore_many(inputs, **kw):
        pipeline.motion_files(inputs)  # logs what it leaves out
        return []

    monkeypatch.setattr(pipeline, "restore_many", restore_many)
    monkeypatch.chdir(tmp_path)
    return data


def test_quiet_silences_the_progress_lines_not_the_results(folder_with_a_licence, capsys):
    argv = ["restore-many", "data", "--out", "out"]
    assert main(argv) == 0
    default = capsys.readouterr()
    assert "data: not motion files, left out: LICENSE.txt" in default.err  # INFO: message alone
    assert "nothing to do" in default.out  # the command's result, on stdout
    for quiet in (["-q", *argv], [*argv, "-q"], [*argv, "--quiet"]):  # before or after the command
        assert main(quiet) == 0
        printed = capsys.readouterr()
        assert printed.err == "", quiet
        assert "nothing to do" in printed.out


def test_verbose_shows_the_debug_lines(motions_dir, capsys):
    walk = str(motions_dir / WALK)
    assert main(["info", walk]) == 0
    assert "debug:" not in capsys.readouterr().err
    for argv in (["-v", "info", walk], ["info", walk, "--verbose"]):
        assert main(argv) == 0
        printed = capsys.readouterr()
        assert f"debug: {walk}: read as deepmimic: 39 frames at 30 fps" in printed.err, argv
        assert "joints" in printed.out  # the table itself is unchanged
    with pytest.raises(SystemExit):  # one or the other
        main(["-q", "-v", "info", walk])
    capsys.readouterr()


def test_the_command_line_handler_formats_plainly_and_is_put_back(capsys):
    log = logging.getLogger("mjxrestore.some_module")
    logger = logging.getLogger("mjxrestore")
    before = logger.level, logger.propagate, list(logger.handlers)
    restore = setup_logging(0)
    log.debug("hidden at INFO")
    log.info("compiled in 3.0 s")
    log.warning("the input floats")
    restore()
    assert capsys.readouterr().err == "compiled in 3.0 s\nwarning: the input floats\n"
    assert (logger.level, logger.propagate, list(logger.handlers)) == before
    restore = setup_logging(-1)
    log.info("hidden with -q")
    log.warning("shown with -q")
    restore()
    assert capsys.readouterr().err == "warning: shown with -q\n"
    assert (logger.level, logger.propagate, list(logger.handlers)) == before


def test_main_leaves_the_logging_as_it_found_it(motions_dir, capsys):
    logger = logging.getLogger("mjxrestore")
    before = logger.level, logger.propagate, list(logger.handlers)
    assert main(["-v", "info", str(motions_dir / WALK)]) == 0
    assert main(["info", str(motions_dir / "nope.bvh")]) == 2  # an error on the way out too
    capsys.readouterr()
    assert (logger.level, logger.propagate, list(logger.handlers)) == before


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def logger_level():
    """Set the `mjxrestore` logger's level in a test (`setLevel`: its caches are cleared)."""
    logger = logging.getLogger("mjxrestore")
    before = logger.level
    yield logger.setLevel
    logger.setLevel(before)


def test_bars_only_on_a_terminal_at_info(monkeypatch, logger_level):
    logger_level(logging.INFO)
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    with bar(total=3) as b:  # a pipe or a log file: no bar
        assert b.disable
    monkeypatch.setattr(sys, "stderr", _Terminal())
    with bar(total=3, desc="adapt") as b:
        assert not b.disable
        b.update(3)
    assert "adapt" in sys.stderr.getvalue()
    with bar(total=3, enabled=False) as b:  # the caller's progress=False
        assert b.disable
    logger_level(logging.WARNING)  # -q
    with bar(total=3) as b:
        assert b.disable


def test_importing_the_library_sets_up_no_logging():
    r = _fresh_python(
        "import logging\n"
        "import mjxrestore, mjxrestore.config, mjxrestore.adaptation, mjxrestore.correction\n"
        "import mjxrestore.pipeline, mjxrestore.cli\n"
        "m = logging.getLogger('mjxrestore')\n"
        "print(len(logging.getLogger().handlers), len(m.handlers), m.level, m.propagate)\n")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["0", "0", "0", "True"]


# A constant that XLA folds at compile time, slowly: the sort of 16,000 values takes the HLO
# evaluator a few seconds on the 2-core machine (the time grows as n log n; 64,000 take 17 s in
# all), so XLA logs its "Constant folding an instruction is taking > 1s" alarm, at ERROR, from C++.
# A faster machine gets the larger constant.
_SLOW_FOLD = """
import numpy as np
import mjxrestore  # first, as the command line does: before JAX
import jax, jax.numpy as jnp
from mjxrestore.progress import quiet_xla
print(quiet_xla(show={show}))
c = np.random.default_rng(0).random({n}).astype(np.float32)
jax.jit(lambda: jnp.sort(jnp.asarray(c) * 3.0 + 1.0)[::100].sum())().block_until_ready()
"""


def test_xla_alarms_are_quiet_unless_asked_for():
    for n in (16_000, 128_000):  # the first constant this machine folds slowly enough
        loud = _fresh_python(_SLOW_FOLD.format(show=True, n=n))  # -v
        assert loud.returncode == 0, loud.stderr
        assert loud.stdout.split() == ["False"]
        if "Constant folding" in loud.stderr:
            break
    else:
        raise AssertionError("XLA logged no slow constant-folding alarm even for 128,000 values: "
                             "the test needs another slow fold to check that it is silenced")
    quiet = _fresh_python(_SLOW_FOLD.format(show=False, n=n))  # the command line's default
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout.split() == ["True"] and "slow_operation_alarm" not in quiet.stderr


def test_a_chosen_xla_log_level_is_left_alone():
    code = "import mjxrestore\nfrom mjxrestore.progress import quiet_xla\nprint(quiet_xla())\n"
    for env in ({"TF_CPP_MIN_LOG_LEVEL": "0"}, {"JAX_LOGGING_LEVEL": "WARNING"}):
        r = _fresh_python(code, **env)
        assert r.returncode == 0 and r.stdout.split() == ["False"], (env, r.stderr)


def test_readme_names_the_flags():
    text = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "-q" in text and "-v" in text and "TF_CPP_MIN_LOG_LEVEL" in text

"""Test set-up: CPU, float32, and JAX's persistent compilation cache shared across runs."""

import gc
import os
import pathlib

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "disable")

import jax  # noqa: E402
import pytest  # noqa: E402

from mjxrestore.compile_cache import ENV_VAR, enable_compilation_cache  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
# The suite's cache lives in the checkout (.jax_cache/) unless MJXRESTORE_JAX_CACHE says
# otherwise (empty: off), with the command line's settings.
_CACHE = os.environ.get(ENV_VAR, str(REPO / ".jax_cache"))
if _CACHE:
    enable_compilation_cache(_CACHE)
SHARED_MOTIONS = REPO.parent / "shared" / "data" / "motions"


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO


@pytest.fixture(scope="session")
def motions_dir() -> pathlib.Path:
    """The real motion capture shipped with the project (copied from ../shared with licences)."""
    return REPO / "mjxrestore" / "data" / "motions"


# XLA:CPU maps each compiled kernel's code into its own memory mappings (a few thousand per MJX
# program) and the kernel allows 65,530 per process (vm.max_map_count): a test process that keeps
# every program it compiled alive crashes with a segfault, first seen while the persistent cache
# serialised the next executable. Programs die with their jitted functions; after each module the
# jit caches are cleared, so a process holds the session fixtures' programs and one module's.
@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    yield
    jax.clear_caches()
    gc.collect()


def pytest_collection_modifyitems(config, items):
    """Under `pytest -n 2 --dist loadgroup` each module runs whole on one worker, so its module
    and session fixtures (compiled programs) are built once, not once per worker; the trainer
    modules share one group (and the `tiny_training` program)."""
    shared = {"test_trainer", "test_trainer_vmap"}
    for item in items:
        name = item.path.stem
        item.add_marker(pytest.mark.xdist_group("training" if name in shared else name))


@pytest.fixture(scope="session")
def tiny_training(motions_dir):
    """(Trainer, jitted iteration) of the tiny pre-training config in tests/tiny_training.py."""
    from tiny_training import tiny_trainer

    trainer = tiny_trainer(motions_dir)
    return trainer, trainer.compile(trainer.init_placed(jax.random.PRNGKey(0)))

"""Import a script of experiments/ as a module, for the tests of its pure parts (the scripts are
not a package)."""

import importlib.util
import pathlib
import sys

EXPERIMENTS = pathlib.Path(__file__).resolve().parents[1] / "experiments"


def load_script(name: str):
    """experiments/<name>.py as the module `name`, registered in sys.modules (dataclasses resolve
    their annotations through it)."""
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod

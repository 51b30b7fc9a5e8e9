"""The imitation env: pure functions over MJX (`imitation.reset`, `imitation.step`), its config, and
a Brax `Env` adapter."""

from mjxrestore.humanoid.mjx_import import mjx as _quiet_mjx_import

_quiet_mjx_import()  # before imitation / brax_env import MJX (see humanoid.mjx_import)

"""The imitation env: pure functions over MJX (`imitation.reset`, `imitation.step`), its config, and
a Brax `Env` adapter."""

"""JAX's persistent compilation cache for the command line.

Every `mjxrestore` command is a new process, and the MJX programs behind `restore`, `adapt` or
`pretrain` take minutes to compile on a CPU (about 300 s for the README's restore on 2 cores).
With the cache on disk the second run of the same settings loads them instead. The CLI turns it
on; library users call `enable_compilation_cache()` themselves (importing the package changes no
JAX setting).

Where: `MJXRESTORE_JAX_CACHE` if set (empty: off), else `$XDG_CACHE_HOME/mjxrestore/jax`, else
`~/.cache/mjxrestore/jax`. A cache directory already configured in JAX (`JAX_COMPILATION_CACHE_DIR`
or `jax.config`) is kept as it is.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping

import jax

ENV_VAR = "MJXRESTORE_JAX_CACHE"


def default_cache_dir(environ: Mapping[str, str] | None = None) -> str | None:
    """The cache directory the CLI uses under `environ` (default os.environ); None when
    MJXRESTORE_JAX_CACHE is set to the empty string."""
    env = os.environ if environ is None else environ
    if ENV_VAR in env:
        return env[ENV_VAR] or None
    base = env.get("XDG_CACHE_HOME") or str(pathlib.Path(env.get("HOME", "~")) / ".cache")
    return str(pathlib.Path(base).expanduser() / "mjxrestore" / "jax")


def enable_compilation_cache(path: str | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache and return its directory (None: left off).

    `path` None takes `default_cache_dir()`. Programs that compile in under a second are not
    stored (the cache would fill with small ones)."""
    configured = jax.config.jax_compilation_cache_dir
    if configured:
        return configured
    path = path or default_cache_dir()
    if not path:
        return None
    pathlib.Path(path).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path

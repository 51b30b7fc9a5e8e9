"""What a user sees while a long job runs: log lines and progress bars.

Every module logs through its own `logging.getLogger(__name__)`, under the `mjxrestore` logger:
progress at INFO, problems at WARNING, detail at DEBUG. The library configures no logging: in
Python the lines show once the application asks for them (`logging.basicConfig(level="INFO")`,
or a handler on the `mjxrestore` logger); the command line sets them up with `setup_logging`
(`-q` WARNING, INFO by default, `-v` DEBUG) and quiets XLA's C++ log with `quiet_xla`.

`bar` wraps the loops one waits on (adaptation iterations, training steps) in a tqdm bar on
stderr, drawn only where the `mjxrestore` logger shows INFO and stderr is a terminal: a log file
or a pipe gets the log lines alone.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable

from tqdm import tqdm

LOGGER = "mjxrestore"


def bar(iterable=None, total: int | None = None, desc: str | None = None,
        enabled: bool = True, **kwargs) -> tqdm:
    """A tqdm bar over `iterable` (or updated by hand, `total` steps), on stderr; off when not
    `enabled` (a caller's `progress=False`), when the `mjxrestore` logger hides INFO (`-q`, or a
    library use that did not ask for INFO) and when stderr is not a terminal."""
    show = enabled and logging.getLogger(LOGGER).isEnabledFor(logging.INFO)
    return tqdm(iterable, total=total, desc=desc, file=sys.stderr, leave=False,
                dynamic_ncols=True, disable=None if show else True, **kwargs)


class _Plain(logging.Formatter):
    """The message alone at INFO (progress reads as before), `level: message` otherwise."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return text if record.levelno == logging.INFO else f"{record.levelname.lower()}: {text}"


class _Handler(logging.Handler):
    """Lines on the stderr of the moment (a test's capture too), written through `tqdm.write`
    so that a bar being drawn stays below them instead of being torn."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging's own policy for a failing handler
            self.handleError(record)


def setup_logging(verbosity: int = 0) -> Callable[[], None]:
    """The command line's logging: the `mjxrestore` logger at WARNING (`verbosity` < 0, `-q`),
    INFO (0) or DEBUG (> 0, `-v`), printed to stderr by one handler of its own (a second call
    replaces it). The lines do not go on to the root logger: a root handler that a dependency
    installed (absl-py calls `logging.basicConfig` on its first log line, which Orbax writes on
    import) would print each twice. Scripts (experiments/) call it too.

    Returns a function that puts the logger back as it was (`cli.main` does, for a process that
    goes on after it: a test, a notebook)."""
    logger = logging.getLogger(LOGGER)
    before = logger.level, logger.propagate, list(logger.handlers)
    for h in [h for h in logger.handlers if isinstance(h, _Handler)]:
        logger.removeHandler(h)
    handler = _Handler()
    handler.setFormatter(_Plain("%(message)s"))
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if verbosity < 0 else
                    logging.DEBUG if verbosity > 0 else logging.INFO)
    logger.propagate = False

    def restore() -> None:
        logger.setLevel(before[0])
        logger.propagate = before[1]
        logger.handlers[:] = before[2]

    return restore


# Whether the user chose XLA's C++ log level: TF_CPP_MIN_LOG_LEVEL is read when JAX loads, and
# JAX sets it to 1 when it is unset, so it is looked at here, before JAX loads (`mjxrestore`
# imports this module first); JAX_LOGGING_LEVEL is JAX's own setting of it.
_XLA_LEVEL_GIVEN = any(k in os.environ for k in ("TF_CPP_MIN_LOG_LEVEL", "JAX_LOGGING_LEVEL"))


def quiet_xla(show: bool = False) -> bool:
    """Silence XLA's C++ log lines, unless `show` (`-v`) or the user chose their level. A long
    MJX compile on a CPU makes XLA log "Constant folding an instruction is taking > 1s" and
    "Very slow compile?" alarms at ERROR, with an HLO dump: nothing for a user to act on.

    TF_CPP_MIN_LOG_LEVEL=3 silences them only when set before JAX loads, which the command line
    cannot do (`import mjxrestore` imports JAX); JAX's `jax_logging_level` sets the same C++
    level at any time (CRITICAL: C++ FATAL only; JAX's own Python loggers at CRITICAL too).
    Returns whether it changed anything."""
    if show or _XLA_LEVEL_GIVEN:
        return False
    import jax  # local: this module is imported before JAX (`_XLA_LEVEL_GIVEN`)

    jax.config.update("jax_logging_level", "CRITICAL")
    return True

"""Stopping a long loop cleanly on Ctrl-C or SIGTERM (a cluster's pre-emption).

The first signal only sets a flag: the loop finishes its step, then checkpoints and exports as it
does at its end, so hours of training are not lost and `resume` continues from there. A second
Ctrl-C raises KeyboardInterrupt at once.

Two users: the trainers hold a `GracefulStop` around their loop and, when they break before the
end, `note_early_stop` it (the command line then exits 128 + the signal, 130 / 143, not 0). The
command line holds a `StopOnSignal` around the commands that adapt clips (restore, restore-many,
adapt, correct, benchmark): their loops call `check` at each iteration or clip boundary, which
raises `Stopped` once a signal came; what is finished by then is on disk already. Library calls
outside either block keep Python's default (KeyboardInterrupt).
"""

from __future__ import annotations

import signal
import sys
import threading


SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _install(handler) -> dict:
    """`handler` for SIGINT and SIGTERM; returns the handlers it replaced ({} outside the main
    thread, where Python cannot install any)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, handler) for s in SIGNALS}


def _restore(previous: dict) -> None:
    for s, old in previous.items():
        signal.signal(s, old)
    previous.clear()


class GracefulStop:
    """Context manager; `requested` turns true at the first SIGINT/SIGTERM inside the block.
    Outside the main thread (where Python cannot install handlers) it never turns true."""

    SIGNALS = SIGNALS

    def __init__(self, what: str = "training"):
        self.what = what
        self.requested = False
        self.signum: int | None = None
        self._previous: dict = {}

    def _handle(self, signum, frame):
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True
        self.signum = signum
        # print, not logging: this runs in a signal handler, where logging's locks (held by the
        # interrupted code) could deadlock; the notice shows whatever the log level
        print(f"\n{signal.Signals(signum).name}: stopping {self.what} after this step (its "
              f"checkpoint and export follow; Ctrl-C again to abort at once)",
              file=sys.stderr, flush=True)

    def __enter__(self) -> "GracefulStop":
        self._previous = _install(self._handle)
        return self

    def __exit__(self, *exc) -> None:
        _restore(self._previous)


# --- the command line's stop ----------------------------------------------------------------------
_signal: list[int] = []        # the signal StopOnSignal received (empty: none)
_early: list[tuple] = []       # (signum, what was kept): a trainer stopped before its end


class Stopped(Exception):
    """A command stopped by SIGINT/SIGTERM at an iteration or clip boundary; the message says
    what was kept and how to go on. `exit_code` is 128 + the signal (130 / 143)."""

    def __init__(self, signum: int, message: str):
        super().__init__(message)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def requested() -> int | None:
    """The signal a `StopOnSignal` block received, or None."""
    return _signal[0] if _signal else None


def check(message: str) -> None:
    """Raise `Stopped(signal, message)` if a signal came (`message`: what is kept, how to go
    on); a no-op outside `StopOnSignal` or before any signal."""
    if _signal:
        raise Stopped(_signal[0], message)


def note_early_stop(stop: GracefulStop, message: str) -> None:
    """A trainer stopped by `stop` before its last iteration: the command line exits 128 + the
    signal with `message` (what was saved, how to resume)."""
    if stop.signum is not None:
        _early.append((stop.signum, message))


def early_stops() -> int:
    """How many early stops are noted and not taken yet: a sweep that sees the count grow
    during one of its runs starts no further run."""
    return len(_early)


def take_early_stop() -> tuple[int, str] | None:
    """The (signal, message) of the first trainer stopped early since the last call, or None."""
    got = _early[0] if _early else None
    _early.clear()
    return got


class StopOnSignal:
    """Context manager of the command line: the first SIGINT/SIGTERM only sets the flag that
    `check` raises on (one line says so); a second Ctrl-C raises KeyboardInterrupt at once.
    With `at_once` (the message), the first signal raises `Stopped` where the command is: for
    commands of seconds, where waiting for a boundary gains nothing."""

    def __init__(self, what: str, boundary: str = "the next iteration", at_once: str = ""):
        self.what, self.boundary, self.at_once = what, boundary, at_once
        self._previous: dict = {}

    def _handle(self, signum, frame):
        if self.at_once:  # a short command: stop where it is (writes are atomic)
            _signal.append(signum)
            raise Stopped(signum, self.at_once)
        if _signal and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if not _signal:
            _signal.append(signum)
            # print, not logging: a signal handler (see GracefulStop._handle)
            print(f"\n{signal.Signals(signum).name}: stopping {self.what} at {self.boundary} "
                  f"(what is finished is kept; Ctrl-C again to abort at once)", file=sys.stderr,
                  flush=True)

    def __enter__(self) -> "StopOnSignal":
        _signal.clear()
        self._previous = _install(self._handle)
        return self

    def __exit__(self, *exc) -> None:
        _restore(self._previous)
        _signal.clear()

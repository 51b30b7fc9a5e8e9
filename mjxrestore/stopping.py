"""Stopping a long training loop cleanly on Ctrl-C or SIGTERM (a cluster's pre-emption).

The first signal only sets a flag: the loop finishes its step, then checkpoints and exports as it
does at its end, so hours of training are not lost and `resume` continues from there. A second
Ctrl-C raises KeyboardInterrupt at once.
"""

from __future__ import annotations

import signal
import sys
import threading


class GracefulStop:
    """Context manager; `requested` turns true at the first SIGINT/SIGTERM inside the block.
    Outside the main thread (where Python cannot install handlers) it never turns true."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, what: str = "training"):
        self.what = what
        self.requested = False
        self._previous: dict = {}

    def _handle(self, signum, frame):
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True
        print(f"\n{signal.Signals(signum).name}: stopping {self.what} after this step (its "
              f"checkpoint and export follow; Ctrl-C again to abort at once)",
              file=sys.stderr, flush=True)

    def __enter__(self) -> "GracefulStop":
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, old in self._previous.items():
            signal.signal(s, old)
        self._previous.clear()

"""Ctrl-C and SIGTERM as a request to stop a training loop between two iterations, with a checkpoint."""

from __future__ import annotations

import signal
import sys
from typing import Any


class StopFlag:
    """First Ctrl-C: finish the current iteration, checkpoint, stop. Second Ctrl-C: stop now (last checkpoint stays)."""

    def __init__(self) -> None:
        self.stop = False
        self._previous: Any = None

    def __enter__(self) -> StopFlag:
        try:
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._previous_term = signal.signal(signal.SIGTERM, self._handle_term)  # `kill PID`: the same clean stop
        except ValueError:  # not in the main thread: no handler, Ctrl-C behaves as usual
            self._previous = None
        return self

    def _handle_term(self, signum: int, frame: Any) -> None:
        self.stop = True

    def _handle(self, signum: int, frame: Any) -> None:
        self.stop = True
        print("\ninterrupt: finishing this iteration and saving a checkpoint (Ctrl-C again to quit now)",
              file=sys.stderr)
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            signal.signal(signal.SIGTERM, self._previous_term)

"""Ctrl-C that always reaches the training loop.

Python raises ``KeyboardInterrupt`` wherever the main thread happens to be when SIGINT arrives.
When that is inside a guard of the ``torch.compile``'d simulator step (checked on every call),
torch treats the exception as a failed guard and drops it, and the run would go on as if nothing
had been pressed. Within ``reliable_interrupt``, Ctrl-C therefore also sets
``vecsim.rollout.STOP``, on which the fused step raises ``KeyboardInterrupt`` again after the call,
outside the guard, until the loop calls ``caught()``. Outside the main thread it does nothing
(signal handlers live there only).
"""

from __future__ import annotations

import contextlib
import signal
import threading

from vecsim.rollout import STOP


class _Pending:
    """What the SIGINT handler and the loop share (both in the main thread)."""

    def __init__(self):
        self.pressed = False

    def handler(self, signum, frame) -> None:
        self.pressed = True
        STOP.set()
        raise KeyboardInterrupt

    def caught(self) -> bool:
        """The loop has its interrupt: the fused step stops raising. Whether Ctrl-C was pressed."""
        STOP.clear()
        return self.pressed


@contextlib.contextmanager
def reliable_interrupt():
    """Within the block, Ctrl-C raises ``KeyboardInterrupt``, again at every fused simulator step
    until the caller calls ``caught()`` on what this yields (module docstring); the previous
    handler comes back afterwards."""
    state = _Pending()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous = signal.signal(signal.SIGINT, state.handler)
    try:
        yield state
    finally:
        state.caught()
        signal.signal(signal.SIGINT, previous)

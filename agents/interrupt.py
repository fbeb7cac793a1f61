"""Ctrl-C that always reaches the training loop.

Python raises ``KeyboardInterrupt`` wherever the main thread happens to be when SIGINT arrives.
When that is inside a guard of a ``torch.compile``'d function (the fused simulator step checks
its guards on every call), torch treats the exception as a failed guard and drops it, and the run
goes on as if nothing had been pressed. ``reliable_interrupt`` therefore keeps raising: after the
first Ctrl-C, a thread interrupts the main thread again every ``retry_s`` seconds until the loop
calls ``caught()``, which it does first thing on the way out, so that cleanup runs undisturbed
(and further Ctrl-C is ignored until the block ends). Outside the main thread it does nothing
(signal handlers live there only).
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import threading


class _Pending:
    """The state shared by the SIGINT handler (main thread), the retrying thread and the loop."""

    def __init__(self, retry_s: float):
        self.pressed = False  # written by the handler only, in the main thread
        self.done = threading.Event()
        self.retry_s = retry_s

    def handler(self, signum, frame) -> None:
        if self.done.is_set():
            return  # a retry that fired just as the loop caught its interrupt
        self.pressed = True
        raise KeyboardInterrupt

    def retry(self) -> None:
        while not self.done.wait(self.retry_s):
            if self.pressed:
                _thread.interrupt_main(signal.SIGINT)

    def caught(self) -> bool:
        """Stop raising; whether Ctrl-C was pressed within the block."""
        self.done.set()
        return self.pressed


@contextlib.contextmanager
def reliable_interrupt(retry_s: float = 0.5):
    """Within the block, Ctrl-C raises ``KeyboardInterrupt`` until the caller calls ``caught()`` on
    what this yields (module docstring); the previous handler comes back afterwards."""
    state = _Pending(retry_s)
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous = signal.signal(signal.SIGINT, state.handler)
    threading.Thread(target=state.retry, daemon=True).start()
    try:
        yield state
    finally:
        state.caught()
        signal.signal(signal.SIGINT, previous)

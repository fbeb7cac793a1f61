"""Ctrl-C that always reaches the training loop.

Python raises ``KeyboardInterrupt`` wherever the main thread happens to be when SIGINT arrives.
When that is inside a guard of a ``torch.compile``'d function (the fused simulator step checks
its guards on every call), torch treats the exception as a failed guard and drops it, and the run
goes on as if nothing had been pressed. ``reliable_interrupt`` therefore keeps raising: after the
first Ctrl-C, a thread interrupts the main thread again every ``retry_s`` seconds until the loop
says it has caught one (``caught``). Outside the main thread it does nothing (signal handlers
live there only).
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import threading


class _Pending:
    """The state shared by the SIGINT handler, the retrying thread and the loop."""

    def __init__(self, retry_s: float):
        self.retry_s = retry_s
        self.lock = threading.Lock()
        self.pending = False
        self.done = threading.Event()

    def handler(self, signum, frame) -> None:
        if self.done.is_set():
            return  # a retry that fired just as the loop caught its interrupt
        with self.lock:
            first, self.pending = not self.pending, True
        if first:
            threading.Thread(target=self._retry, daemon=True).start()
        raise KeyboardInterrupt

    def _retry(self) -> None:
        while not self.done.wait(self.retry_s):
            with self.lock:
                if self.pending:
                    _thread.interrupt_main(signal.SIGINT)

    def caught(self) -> None:
        """The loop has its KeyboardInterrupt: stop raising more."""
        with self.lock:
            self.pending = False
            self.done.set()


@contextlib.contextmanager
def reliable_interrupt(retry_s: float = 0.5):
    """Within the block, Ctrl-C raises ``KeyboardInterrupt`` until the caller calls ``caught()`` on
    what this yields (module docstring); the previous handler comes back afterwards."""
    state = _Pending(retry_s)
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous = signal.signal(signal.SIGINT, state.handler)
    try:
        yield state
    finally:
        state.caught()
        signal.signal(signal.SIGINT, previous)

"""Ctrl-C (and SIGTERM, what a scheduler or a container stop sends) that always reaches the
training loop.

Python raises ``KeyboardInterrupt`` wherever the main thread happens to be when SIGINT arrives.
When that is inside a guard of the ``torch.compile``'d simulator step (checked on every call),
torch treats the exception as a failed guard and drops it, and the run would go on as if nothing
had been pressed. Within ``reliable_interrupt``, Ctrl-C or SIGTERM therefore also sets
``vecsim.physics.rollout.STOP``, on which the fused step raises ``KeyboardInterrupt`` again after the call,
outside the guard, until the loop calls ``caught()``. SIGTERM is handled as Ctrl-C is (the loop
checkpoints and says how to resume), and ``signal_name`` says which arrived. Outside the main
thread it does nothing (signal handlers live there only).
"""

from __future__ import annotations

import contextlib
import signal
import threading

from vecsim.physics.rollout import STOP


class _Pending:
    """What the SIGINT handler and the loop share (both in the main thread)."""

    def __init__(self):
        self.pressed = False
        self.signal_name = "SIGINT"

    def handler(self, signum, frame) -> None:
        if not self.pressed:
            self.signal_name = signal.Signals(signum).name
        self.pressed = True
        STOP.set()
        raise KeyboardInterrupt

    def caught(self) -> bool:
        """The loop has its interrupt: the fused step stops raising. Whether Ctrl-C was pressed."""
        STOP.clear()
        return self.pressed


@contextlib.contextmanager
def reliable_interrupt():
    """Within the block, Ctrl-C or SIGTERM raises ``KeyboardInterrupt``, again at every fused
    simulator step until the caller calls ``caught()`` on what this yields (module docstring); the
    previous handlers come back afterwards."""
    state = _Pending()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    previous = {sig: signal.signal(sig, state.handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        state.caught()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during training: ``update`` is the last update done, ``advice`` what
    resumes it, ``reason`` what stopped it, ``exit_code`` the shell's for that signal."""

    def __init__(self, update: int, checkpointed: int, signal_name: str = "SIGINT"):
        super().__init__(update)
        self.update = update
        self.reason = "interrupted" if signal_name == "SIGINT" else f"stopped by {signal_name}"
        self.exit_code = 143 if signal_name == "SIGTERM" else 130
        self.advice = (
            f"--resume continues from update {checkpointed}"
            if checkpointed
            else "no checkpoint was written yet"
        )

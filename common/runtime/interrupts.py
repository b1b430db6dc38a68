"""Ctrl-C reaches every process of the project, however it was started."""
from __future__ import annotations

import signal
import threading


def allow_interrupt() -> None:
    """Let SIGINT raise KeyboardInterrupt even when the process was started with SIGINT ignored (a shell without
    job control starts every ``&`` command so, and children inherit it); a handler the process installed stays.
    Called where the project promises that Ctrl-C ends a wait: opening a session, a client command's wait."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)

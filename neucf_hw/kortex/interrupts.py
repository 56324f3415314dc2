"""Ctrl-C between a connection's steps, never inside one.

Python raises KeyboardInterrupt in the main thread at almost any bytecode. Landing inside a
client's bookkeeping (which thread reads the socket, which requests still wait, a TCP frame half
taken in) it could leave the connection unable to hear its answers: a Stop sent after Ctrl-C was
carried out by the arm but its answer never read, so the Stop timed out.

While the main thread is in a held section (``hold``/``release``), the SIGINT handler installed
here only notes the signal; the section raises KeyboardInterrupt at its next safe point
(``check``: the router looks between reads, at most one read slice, 50 ms, later) or when it is
released, its books balanced. Outside held sections the handler is Python's own. It is put in
place only over Python's default handler: a program that set its own keeps it (and its own
behaviour). Other threads never receive KeyboardInterrupt, so their sections cost one comparison.
"""
from __future__ import annotations

import signal
import threading
from typing import Callable

SLICE_S = 0.05  # how long a held wait sleeps before it looks for a Ctrl-C again
REDELIVER_S = 0.01  # how soon a signal's exception that Python had to drop is delivered again
_MAIN = threading.main_thread().ident
_get_ident = threading.get_ident


class _State:
    depth = 0  # the main thread's nesting of held sections
    noted = False  # a SIGINT came during one


_state = _State()


def _on_sigint(signum: int, frame: object) -> None:
    if _state.depth:
        _state.noted = True
        return
    signal.default_int_handler(signum, frame)


def install() -> bool:
    """Put the handler in place from the main thread, over Python's default handler only; True
    when it is in place."""
    if _get_ident() != _MAIN:
        return False
    current = signal.getsignal(signal.SIGINT)
    if current is _on_sigint:
        return True
    if current is not signal.default_int_handler:
        return False
    signal.signal(signal.SIGINT, _on_sigint)
    return True


def installed() -> bool:
    return signal.getsignal(signal.SIGINT) is _on_sigint


def hold() -> bool:
    """Enter a held section; the result goes to ``release``."""
    if _get_ident() != _MAIN:
        return False
    _state.depth += 1
    return True


def release(held: bool) -> None:
    """Leave a held section; a Ctrl-C noted during it is raised once the outermost one ends."""
    if held:
        _state.depth -= 1
        if not _state.depth and _state.noted:
            _state.noted = False
            raise KeyboardInterrupt


def check() -> None:
    """A safe point inside a held section: raise a Ctrl-C noted so far."""
    if _state.noted and _get_ident() == _MAIN:
        _state.noted = False
        raise KeyboardInterrupt


def redelivering(kind: type[BaseException], deliver: Callable[[], None], previous: Callable) -> Callable:
    """A ``sys.unraisablehook`` for a program whose signal handler raises ``kind``.

    Where the signal lands in a weakref callback or a ``__del__``, Python cannot raise: it prints
    "Exception ignored" with a traceback and carries on, and the Ctrl-C or stop is lost. This hook
    calls ``deliver`` (which signals again) a moment later instead, quietly; other reports go to
    ``previous``.
    """
    def hook(info) -> None:
        if info.exc_type is not None and issubclass(info.exc_type, kind):
            timer = threading.Timer(REDELIVER_S, deliver)
            timer.daemon = True
            timer.start()
            return
        previous(info)
    return hook

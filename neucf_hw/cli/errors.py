"""How every ``neucf`` command fails: one line on stderr, the right exit code, no traceback
(``--log-level DEBUG`` logs it)."""
from __future__ import annotations

import _thread
import logging
import sys
from typing import Callable

from ..kortex import interrupts

log = logging.getLogger("neucf_hw.cli")

EXIT_FAILURE = 1  # the arm, the camera or the network failed at run time
EXIT_USAGE = 2  # bad input: arguments, files, an output folder in use
EXIT_INTERRUPTED = 130  # Ctrl-C


class CliError(Exception):
    """A message for the user and the exit code that goes with it."""

    def __init__(self, message: str, code: int = EXIT_USAGE) -> None:
        super().__init__(message)
        self.code = code


def _code_for(exc: BaseException) -> int:
    from ..arm import ArmError
    from ..camera.errors import CameraError

    if isinstance(exc, ArmError):
        return EXIT_FAILURE  # before ValueError: a refused session is the arm's answer, not bad input
    if isinstance(exc, ValueError):
        return EXIT_USAGE  # scenario, calibration, table frame, output folder, URL: all ValueErrors
    if isinstance(exc, (CameraError, OSError, RuntimeError, TimeoutError)):
        return EXIT_FAILURE
    try:
        import grpc

        if isinstance(exc, grpc.RpcError):
            return EXIT_FAILURE
    except ImportError:  # pragma: no cover
        pass
    raise exc


def _say(message: str) -> None:
    print(f"neucf: {message}", file=sys.stderr, flush=True)


def one_line(text: str) -> str:
    """A library's message on one line: a traceback inside it (a remote server's, as Ray's client
    passes on) is cut to its last line, the exception; other line breaks become spaces."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    starts = [i for i, line in enumerate(lines) if line.startswith("Traceback (most recent call last)")]
    if starts:
        lines = lines[:starts[0]] + lines[-1:]
    return " ".join(lines)


def guarded(run: Callable[[], int]) -> int:
    """Run a command; turn what it raises into a line and an exit code."""
    running = True

    def interrupt_again() -> None:  # not once the command is over: it would land outside this guard
        if running:
            _thread.interrupt_main()

    previous_hook = sys.unraisablehook  # a Ctrl-C Python had to drop is raised again, not lost
    sys.unraisablehook = interrupts.redelivering(KeyboardInterrupt, interrupt_again, previous_hook)
    try:
        return run()
    except CliError as exc:
        _say(str(exc))
        return exc.code
    except KeyboardInterrupt:
        _say("interrupted")
        return EXIT_INTERRUPTED
    except Exception as exc:
        code = _code_for(exc)
        log.debug("command failed", exc_info=True)
        text = str(exc) or type(exc).__name__
        if hasattr(exc, "details") and callable(exc.details):  # grpc.RpcError
            text = f"the emulator's scene service did not answer: {exc.details()}"
        _say(one_line(text))
        return code
    finally:
        running = False
        sys.unraisablehook = previous_hook

"""User-facing errors and the CLI wrapper that turns them into one line."""

from __future__ import annotations

import signal
import sys
from typing import Any, Callable, NoReturn


class UserError(Exception):
    """A mistake of the user (bad flag, bad file, bad value): one line, no traceback.

    ``exit_code`` 2 is used for usage and configuration errors, 1 for failures
    at run time (a bus that cannot be opened, a process that failed).
    """

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class ConfigError(UserError):
    """A configuration file is unreadable, malformed or holds a wrong value."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an interrupt so that ``finally`` blocks close logs and stop
    child processes; the CLI exits 143 (128 + SIGTERM) with one line."""


def fail(message: str, exit_code: int = 2) -> NoReturn:
    raise UserError(message, exit_code)


def sigterm_as_interrupt() -> Any:
    """Install a SIGTERM handler raising ``Terminated``; returns the previous handler."""

    def handler(signum: int, frame: Any) -> None:  # noqa: ARG001
        raise Terminated

    return signal.signal(signal.SIGTERM, handler)


def run_cli(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> NoReturn:
    """Run a CLI entry point; print ``error: ...`` and exit non-zero on user errors,
    on interrupts (130, SIGTERM 143) and on I/O errors (1), never a traceback for those."""
    try:
        code = main(argv)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = exc.exit_code
    except Terminated:
        print("\nerror: terminated (SIGTERM)", file=sys.stderr)
        code = 143
    except KeyboardInterrupt:
        print("\nerror: interrupted", file=sys.stderr)
        code = 130
    except BrokenPipeError:
        code = 0
    except RecursionError:
        print("error: input nested too deeply", file=sys.stderr)
        code = 2
    except OSError as exc:  # a file or device that fails under us: one line naming it
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        code = 1
    sys.exit(code)

"""User-facing errors and the CLI wrapper that turns them into one line."""

from __future__ import annotations

import sys
from typing import Callable, NoReturn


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


def fail(message: str, exit_code: int = 2) -> NoReturn:
    raise UserError(message, exit_code)


def run_cli(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> NoReturn:
    """Run a CLI entry point; print ``error: ...`` and exit non-zero on user errors."""
    try:
        code = main(argv)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = exc.exit_code
    except KeyboardInterrupt:
        code = 130
    except BrokenPipeError:
        code = 0
    sys.exit(code)

"""The toolkit's own errors and the exit codes of DESIGN.md.

0 done; 1 a bug; 2 the input or the flags are unusable; 3 the input was
damaged, the recoverable part was processed and the output written; 4 the
filters could not follow the data (innovations grossly inconsistent: frames,
units or time are likely wrong), said on stderr and in the summary.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_BUG = 1
EXIT_USAGE = 2
EXIT_DAMAGED = 3
EXIT_INCONSISTENT = 4


class ToolkitError(Exception):
    """An error a user can act on: one line naming the file/channel/key and what to do.

    The CLI prints ``str(err)`` on one line and exits with ``err.exit_code``.
    """

    exit_code: int = EXIT_USAGE

    def __init__(self, message: str, *, exit_code: int | None = None) -> None:
        # one line, always: a multi-line message would read like a traceback
        super().__init__(" ".join(str(message).split()))
        if exit_code is not None:
            self.exit_code = exit_code


class ConfigError(ToolkitError):
    """A scenario, filter or mapping file is unusable (names file and key)."""


class InputError(ToolkitError):
    """A recording or table is unusable (names file and channel)."""


class DamagedInputError(ToolkitError):
    """Raised only where a partial result is impossible; normally damage is reported, not raised."""

    exit_code = EXIT_DAMAGED

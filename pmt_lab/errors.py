"""Exceptions that map onto the CLI's exit codes.

Core code raises these; only the CLI turns them into exit codes and messages
(0 ok, 1 failure of the work, 2 bad input).
"""


class PmtLabError(Exception):
    """Base of every error the station reports to a person."""

    exit_code = 1


class BadInputError(PmtLabError):
    """Input given by a person or a file is invalid; the message says what and where."""

    exit_code = 2


class WorkFailedError(PmtLabError):
    """The input was fine but the work could not be done."""

    exit_code = 1

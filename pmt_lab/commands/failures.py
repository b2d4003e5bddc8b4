"""Third-party exceptions that are a person's input, not a bug: their messages.

The CLI reports :class:`~pmt_lab.errors.PmtLabError` as a message and an exit code;
anything else is a traceback, which is right for a bug and wrong for a database URL
with an unknown dialect, a file that is not an SQLite database, an unknown migration
revision or an output folder under a file. :func:`translate` turns exactly those into
the project's errors (and nothing else: a bug still shows its traceback). Messages pass
through :func:`pmt_lab.config.redact_urls`: a URL's password never reaches the terminal.
"""

from __future__ import annotations

from pmt_lab.errors import BadInputError, PmtLabError, WorkFailedError


def _first_line(exc: BaseException) -> str:
    text = str(getattr(exc, "orig", None) or exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def translate(exc: Exception) -> PmtLabError | None:
    """The project's error for a known third-party exception, else None."""
    from pmt_lab.config import redact_urls

    module = type(exc).__module__
    name = type(exc).__name__
    if module.startswith("sqlalchemy"):
        if name in ("NoSuchModuleError", "ArgumentError"):
            return BadInputError(redact_urls(f"database URL: {_first_line(exc)}"))
        message = _first_line(exc)
        if "file is not a database" in message or "not a database" in message:
            return BadInputError(f"the database file is not an SQLite database ({message})")
        if name == "OperationalError":
            return WorkFailedError(redact_urls(f"cannot use the database: {message}"))
        return None
    if module.startswith("alembic") and name == "CommandError":
        return BadInputError(f"migration: {exc}")
    if isinstance(exc, NotADirectoryError | FileExistsError | IsADirectoryError):
        where = exc.filename if exc.filename is not None else "the path"
        return BadInputError(f"cannot write {where}: {exc.strerror} (a file is in the way)")
    return None

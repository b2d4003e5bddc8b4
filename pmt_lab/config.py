"""Station config: a pydantic-settings tree read from a TOML file and the environment.

Where values come from, lowest priority first:

1. the defaults below;
2. the TOML file: ``--config FILE``, else ``$PMT_LAB_CONFIG``, else
   ``<user config dir>/pmt-lab/config.toml`` (platformdirs; ``~/.config/pmt-lab`` on Linux);
3. environment variables for single fields, ``PMT_LAB_<SECTION>__<FIELD>``
   (e.g. ``PMT_LAB_STATION__OPERATOR=ada``);
4. command-line overrides such as ``--db URL``.

Nothing here builds a device, an engine or a connection, and nothing is read at import
time: :func:`load_settings` does the reading when a command asks for it. Database
passwords never sit in the TOML file (loading one is an error) and never appear in
``config show`` or a log line: they come from ``PMT_LAB_DATABASE__PASSWORD``, ``PGPASSWORD``
or the standard PostgreSQL password file.
"""

from __future__ import annotations

import ast
import functools
import getpass
import inspect
import os
import re
import socket
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import platformdirs
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SecretStr,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_settings import BaseSettings, EnvSettingsSource, SettingsConfigDict

from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    # SQLAlchemy is imported where a URL is parsed: it is a third of ``pmt-lab status``'s
    # start-up, and the default database (a SQLite file) needs no parsing to be shown.
    from sqlalchemy.engine import URL

APP_NAME = "pmt-lab"
ENV_PREFIX = "PMT_LAB_"
CONFIG_ENV_VAR = "PMT_LAB_CONFIG"


def default_config_path() -> Path:
    """Return the platform's conventional location of the station config file."""
    return Path(platformdirs.user_config_dir(APP_NAME)) / "config.toml"


def default_data_dir() -> Path:
    """Return the platform's conventional folder for the database and the file store."""
    return Path(platformdirs.user_data_dir(APP_NAME))


def _default_operator() -> str:
    try:
        return getpass.getuser()
    except (KeyError, OSError):  # no passwd entry, e.g. in a bare container
        return "operator"


class _Section(BaseModel):
    # The docstrings under the fields are read by default_config_text, not by pydantic's
    # use_attribute_docstrings: that parses this module once per class at import, a fifth of
    # ``pmt-lab status``'s start-up.
    model_config = ConfigDict(extra="forbid")


class StationSection(_Section):
    """Who and where: written into every event and measurement."""

    name: str = Field(default_factory=socket.gethostname, min_length=1, max_length=64)
    """Station name recorded with every event and measurement (default: the host name)."""

    operator: str = Field(default_factory=_default_operator, min_length=1, max_length=64)
    """Operator recorded when a command does not name one (default: the login name)."""

    max_consecutive_faults: int = Field(default=3, ge=1, le=100)
    """Faults of one protocol step in a row after which the run stops, safe and paused,
    with the reason (instead of being retried without end), 1 to 100."""


class DatabaseSection(_Section):
    """The sample database and the file store beside it."""

    url: str | None = None
    """SQLAlchemy URL, e.g. ``postgresql+psycopg://pmt@db.lab/pmt``; empty means the SQLite
    file ``pmt-lab.sqlite`` in ``data_dir``. Never put a password here."""

    password: SecretStr | None = None
    """Database password; only from the environment (``PMT_LAB_DATABASE__PASSWORD``).
    ``PGPASSWORD`` and ``~/.pgpass`` also work, read by the PostgreSQL client library."""

    data_dir: Path = Field(default_factory=default_data_dir)
    """Folder of the default SQLite file, its backups and the content-addressed file store."""

    backup_keep: int = Field(default=10, ge=1, le=1000)
    """How many SQLite backups (taken before each migration) to keep, 1–1000."""

    @field_validator("url")
    @classmethod
    def _url_parses(cls, value: str | None) -> str | None:
        if value in (None, ""):
            return None
        assert value is not None
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import ArgumentError

        try:
            make_url(value)
        except ArgumentError as exc:
            raise ValueError(f"not an SQLAlchemy URL ({exc})") from None
        return value


SimFault = Literal["disconnect", "timeout", "garbage", "busy", "overload", "never-stable"]


class DeviceSection(_Section):
    """One instrument: where to reach it, or ``sim`` for the built-in simulator."""

    url: str = "sim"
    """``sim`` (simulated), a serial port (``/dev/ttyUSB0``), ``socket://HOST:PORT``, or a
    VISA resource (``USB0::0x1313::0x80C8::SERIAL::INSTR``)."""

    timeout: float = Field(default=2.0, gt=0.0, le=60.0)
    """Read timeout in s, above 0 and at most 60."""

    sim_seed: int = Field(default=0, ge=0, le=2**32 - 1)
    """Seed of the simulator's noise (url ``sim``, and ``pmt-lab sim``), 0 to 2³²−1."""

    sim_speed: float = Field(default=1.0, gt=0.0, le=1e6)
    """Simulator clock seconds per wall second in ``pmt-lab sim`` (60: a minute per
    second), above 0 and at most 10⁶."""

    sim_faults: list[SimFault] = Field(default_factory=list)
    """Faults the simulator injects from the start: any of ``disconnect``, ``timeout``,
    ``garbage``, ``busy``, ``overload``, ``never-stable``."""


class BalanceSection(DeviceSection):
    """Analytical balance speaking MT-SICS (Mettler Toledo), serial line settings."""

    baudrate: Literal[1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200] = 9600
    """Serial speed in baud; the balance's own setting (MT-SICS default 9600)."""

    parity: Literal["N", "E", "O"] = "N"
    """Serial parity: ``N`` none, ``E`` even, ``O`` odd (MT-SICS default none)."""

    bytesize: Literal[7, 8] = 8
    """Serial data bits, 7 or 8 (MT-SICS default 8)."""

    stopbits: Literal[1, 2] = 1
    """Serial stop bits, 1 or 2."""

    stable_timeout: float = Field(default=30.0, gt=0.0, le=600.0)
    """How long to wait in s for a stable weighing (``S``), above 0 and at most 600."""


class CaliperSection(DeviceSection):
    """Caliper readout (Mitutoyo USB-ITN style); manual entry always remains possible."""

    url: str = "manual"
    """``manual`` (typed entry only), ``sim``, ``usb-itn`` (the Mitutoyo USB-ITN cable
    through pyusb), or the readout's virtual COM port."""


class PrinterSection(_Section):
    """The resin printer whose LCD exposes the bitmap."""

    profile: str = "photon-mono-2"
    """Printer profile name: its resolution, pixel pitch, mirroring and file format
    (``photon-mono-2``, ``photon-mono-x-6k``, ``photon-mono``, ``photon-mono-se``)."""

    usb_folder: Path | None = None
    """Mounted USB stick (or USB-gadget folder) the job is written to; empty: ask."""

    sim_speed: float = Field(default=1.0, gt=0.0, le=1e6)
    """Simulated printer's clock seconds per wall second (``pmt-lab sim printer``), above 0
    and at most 10⁶."""

    sim_faults: list[SimFault] = Field(default_factory=list)
    """Faults the simulated printer injects from the start (``busy``, ``disconnect``)."""

    @field_validator("profile")
    @classmethod
    def _known_profile(cls, value: str) -> str:
        from pmt_lab.printers import PROFILES

        if value not in PROFILES:
            raise ValueError(f"unknown printer profile; allowed: {', '.join(sorted(PROFILES))}")
        return value


class LampSection(DeviceSection):
    """The 405 nm post-cure flood lamp (Thorlabs DC2200 or simulator)."""

    irradiance: float = Field(default=20.0, gt=0.0, le=200.0)
    """Target irradiance at the film in mW/cm², above 0 and at most 200."""

    current: float = Field(default=0.7, gt=0.0, le=10.0)
    """LED drive current in A for the post-cure (set it with the radiometer so the film
    sees ``irradiance``), above 0 and at most 10."""

    max_current: float = Field(default=1.0, gt=0.0, le=10.0)
    """Station limit on the LED current in A (the LED's rating), above 0 and at most 10."""

    @model_validator(mode="after")
    def _current_within_limit(self) -> LampSection:
        # refused at start: the driver would refuse it only at the post-cure, 36 protocol
        # hours into a run
        if self.current > self.max_current:
            raise ValueError(
                f"lamp.current {self.current:g} A is above lamp.max_current "
                f"{self.max_current:g} A (the LED's limit); lower the current or raise the limit"
            )
        return self


class RadiometerSection(DeviceSection):
    """Power meter (Thorlabs PM100 family) measuring the lamp at the film plane."""

    sensor_area: float = Field(default=0.709, gt=0.0, le=100.0)
    """Sensor aperture area in cm² (S120VC: Ø 9.5 mm → 0.709), above 0 and at most 100."""

    wavelength: float = Field(default=405.0, ge=200.0, le=1100.0)
    """Correction wavelength in nm (the lamp's), 200 to 1100."""


class NotifySection(_Section):
    """Who is told when the bench needs a person (apprise URLs: e-mail, Matrix, ntfy, …)."""

    urls: list[str] = Field(default_factory=list)
    """Apprise URLs to notify, e.g. ``ntfys://lab-bench-1`` or ``mailtos://user:pass@host``;
    empty: no notifications. They carry credentials: ``config show`` and logs redact them."""

    prompt_idle: float = Field(default=300.0, ge=0.0, le=86400.0)
    """A prompt is sent only when nobody has answered one for this long, in s (the person
    at the bench needs no message), 0 to 86 400."""

    retries: int = Field(default=5, ge=0, le=50)
    """How often a failed notification is tried again before it is given up, 0 to 50."""

    retry_delay: float = Field(default=5.0, gt=0.0, le=600.0)
    """Wait in s before the first retry; it doubles with each retry, above 0 and at most
    600."""

    retry_max_delay: float = Field(default=300.0, gt=0.0, le=3600.0)
    """Longest wait between retries in s, above 0 and at most 3600."""

    drain: float = Field(default=10.0, ge=0.0, le=600.0)
    """How long in s a program that ends waits for notifications still being sent, 0 to
    600."""


class SweepSection(_Section):
    """Design sweeps (``pmt-lab sweep``) on Dask."""

    scheduler: str | None = None
    """Dask scheduler address, e.g. ``tcp://cluster.lab:8786``; empty: a local cluster on
    this machine (``--scheduler`` overrides it)."""

    workers: int = Field(default=0, ge=0, le=1024)
    """Worker processes of the local cluster, 1 to 1024; 0: one per CPU core."""

    cache_dir: Path | None = None
    """Folder of the finished sweep points, shared by every sweep (default:
    ``sweep-points`` in ``database.data_dir``); put it on shared storage to share points
    between machines."""

    @field_validator("scheduler", "cache_dir", mode="before")
    @classmethod
    def _empty_is_unset(cls, value: object) -> object:
        return None if value == "" else value


#: Dotted config fields whose values are secrets: never shown, never logged.
SECRET_FIELDS = frozenset({"database.password", "notify.urls"})


def is_secret(name: str) -> bool:
    """Whether the dotted field ``name`` (or a list item of it) holds a secret."""
    return any(name == field or name.startswith(f"{field}.") for field in SECRET_FIELDS)


class Settings(BaseSettings):
    """The whole station config. Every field has a default, so an empty file is valid."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX,
        env_nested_delimiter="__",
        extra="forbid",
    )

    station: StationSection = Field(default_factory=StationSection)
    """Station identity."""

    database: DatabaseSection = Field(default_factory=DatabaseSection)
    """Sample database."""

    balance: BalanceSection = Field(default_factory=BalanceSection)
    """Analytical balance (Mettler Toledo MT-SICS)."""

    lamp: LampSection = Field(default_factory=LampSection)
    """Post-cure lamp (Thorlabs DC2200)."""

    radiometer: RadiometerSection = Field(default_factory=RadiometerSection)
    """Power meter for the lamp's irradiance (Thorlabs PM100 family)."""

    printer: PrinterSection = Field(default_factory=PrinterSection)
    """LCD resin printer."""

    caliper: CaliperSection = Field(default_factory=CaliperSection)
    """Caliper readout."""

    notify: NotifySection = Field(default_factory=NotifySection)
    """Notifications when the bench needs a person."""

    sweep: SweepSection = Field(default_factory=SweepSection)
    """Design sweeps on Dask."""

    @classmethod
    def settings_customise_sources(cls, settings_cls, init_settings, *args, **kwargs):  # type: ignore[no-untyped-def]
        # Only explicit init values: load_settings merges file, env and CLI itself so it
        # can say where each value came from.
        return (init_settings,)

    def database_url(self) -> URL:
        """Return the effective database URL, with the password from the environment."""
        from sqlalchemy.engine import URL, make_url

        if self.database.url is None:
            path = self.database.data_dir / "pmt-lab.sqlite"
            return URL.create("sqlite", database=str(path))
        url = make_url(self.database.url)
        if self.database.password is not None:
            url = url.set(password=self.database.password.get_secret_value())
        return url

    def database_shown(self) -> str:
        """The effective database URL as people may see it (password hidden).

        The same text as ``database_url().render_as_string(hide_password=True)``; the default
        SQLite file is written out without importing SQLAlchemy.
        """
        if self.database.url is None:
            return f"sqlite:///{self.database.data_dir / 'pmt-lab.sqlite'}"
        return self.database_url().render_as_string(hide_password=True)


Source = Literal["default", "file", "env", "cli"]


@dataclass(frozen=True)
class LoadedSettings:
    """Settings plus where each leaf value came from."""

    settings: Settings
    file: Path
    file_exists: bool
    origins: Mapping[str, str]
    """Dotted field name → ``default``, ``file <path>``, ``env <VAR>`` or ``cli <option>``."""


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _deep_merge(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise BadInputError(f"cannot read config file {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise BadInputError(
            f"config file {path} is not UTF-8 text (byte {exc.start}); TOML files are UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BadInputError(f"config file {path} is not valid TOML: {exc}") from None


def _nested(dotted: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, value in dotted.items():
        node = out
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def _field_constraints(loc: tuple[str | int, ...]) -> str:
    """Describe the allowed range of a field from its pydantic metadata, if any."""
    model: type[BaseModel] = Settings
    info = None
    for part in loc:
        fields = model.model_fields
        if not isinstance(part, str) or part not in fields:
            return ""
        info = fields[part]
        annotation = info.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            model = annotation
    if info is None:
        return ""
    bounds = []
    for item in info.metadata:
        for attr, word in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            limit = getattr(item, attr, None)
            if limit is not None:
                bounds.append(f"{word} {limit}")
    return f"; allowed: {' and '.join(bounds)}" if bounds else ""


def _describe_error(
    exc: ValidationError, origins: Mapping[str, str], raw: Mapping[str, Any]
) -> str:
    lines = []
    for error in exc.errors():
        loc = tuple(error["loc"])
        name = ".".join(str(p) for p in loc)
        origin = origins.get(name) or next(
            (o for key, o in origins.items() if key.startswith(f"{name}.")), "default"
        )
        value = raw.get(name, error.get("input"))
        if error["type"] == "extra_forbidden":
            lines.append(f"{origin}: unknown field {name!r}")
            continue
        shown = "<redacted>" if is_secret(name) else repr(value)
        lines.append(f"{origin}: field {name} = {shown}: {error['msg']}{_field_constraints(loc)}")
    return redact_urls("invalid config:\n  " + "\n  ".join(lines))


#: ``scheme://user:password@``: the password part of a URL's user information.
_URL_PASSWORD = re.compile(r"(?P<head>[A-Za-z][\w+.-]*://[^\s:/@'\"]*:)[^\s@'\"]*@")


def redact_urls(text: str) -> str:
    """``text`` with the password of every URL in it replaced by ``***``: a value that
    fails validation (a bad port, say) is shown to say what is wrong, never its secret."""
    return _URL_PASSWORD.sub(r"\g<head>***@", text)


def _env_values() -> dict[str, Any]:
    source = EnvSettingsSource(Settings, env_prefix=ENV_PREFIX, env_nested_delimiter="__")
    values = source()
    return {k: v for k, v in values.items() if k in Settings.model_fields}


def _env_var_name(dotted: str) -> str:
    return ENV_PREFIX + dotted.upper().replace(".", "__")


def load_settings(
    config_file: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> LoadedSettings:
    """Read the station config from its file, the environment and overrides.

    Parameters
    ----------
    config_file
        Explicit config file (``--config``); must exist. ``None`` uses ``$PMT_LAB_CONFIG``
        or the default location, which may be absent (then defaults apply).
    overrides
        Dotted field name → value from the command line, e.g. ``{"database.url": URL}``;
        ``None`` values are ignored.

    Raises
    ------
    BadInputError
        The file is unreadable or not TOML, holds a password, or a value is out of range;
        the message names the file or variable, the field, the value and the allowed range.
    """
    explicit = config_file if config_file is not None else os.environ.get(CONFIG_ENV_VAR)
    path = Path(explicit).expanduser() if explicit else default_config_path()
    if explicit and not path.is_file():
        source = "--config" if config_file is not None else CONFIG_ENV_VAR
        raise BadInputError(f"config file {path} (from {source}) does not exist")
    file_values = _read_toml(path) if path.is_file() else {}
    file_flat = _flatten(file_values)
    if "database.password" in file_flat or _url_has_password(file_flat.get("database.url")):
        raise BadInputError(
            f"config file {path}: database passwords must not be stored in the file; set "
            "PMT_LAB_DATABASE__PASSWORD or PGPASSWORD, or use ~/.pgpass"
        )
    env_flat = _flatten(_env_values())
    cli_flat = {k: v for k, v in (overrides or {}).items() if v is not None}

    origins: dict[str, str] = {}
    raw: dict[str, Any] = {}
    for name, value in file_flat.items():
        origins[name], raw[name] = f"file {path}", value
    for name, value in env_flat.items():
        origins[name], raw[name] = f"env {_env_var_name(name)}", value
    for name, value in cli_flat.items():
        origins[name], raw[name] = f"cli {name}", value
    merged = _deep_merge(_deep_merge(file_values, _nested(env_flat)), _nested(cli_flat))
    try:
        settings = Settings(**merged)
    except ValidationError as exc:
        raise BadInputError(_describe_error(exc, origins, raw)) from None
    return LoadedSettings(settings, path, path.is_file(), origins)


def _url_has_password(url: object) -> bool:
    if not isinstance(url, str) or not url:
        return False
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(url).password is not None
    except (ArgumentError, ValueError):  # ValueError: a port that is not a number
        return False


def effective_values(loaded: LoadedSettings) -> list[tuple[str, str, str]]:
    """Return ``(dotted name, shown value, origin)`` for every leaf, passwords redacted."""
    settings = loaded.settings
    dumped = _flatten(settings.model_dump(mode="json"))
    rows = []
    for name, value in dumped.items():
        if name == "database.password":
            shown = "<set>" if value is not None else "<not set>"
        elif name == "database.url":
            shown = settings.database_url().render_as_string(hide_password=True)
        elif name == "notify.urls":
            from pmt_lab.notify import redact_url

            shown = ", ".join(redact_url(url) for url in value)
        else:
            shown = "" if value is None else str(value)
        rows.append((name, shown, loaded.origins.get(name, "default")))
    return rows


def default_config_text() -> str:
    """Return a commented TOML file listing every field with its default and meaning."""
    lines = [
        "# pmt-lab station config.",
        "# Every field is optional: a commented line shows the default.",
        f"# Environment variables override single fields: {ENV_PREFIX}<SECTION>__<FIELD>.",
        "# Never store a database password here; use PMT_LAB_DATABASE__PASSWORD or ~/.pgpass.",
        "",
    ]
    for section_name, section_field in Settings.model_fields.items():
        annotation = section_field.annotation
        assert isinstance(annotation, type) and issubclass(annotation, BaseModel)
        lines.append(f"# {_field_doc(Settings, section_name)}".rstrip())
        lines.append(f"[{section_name}]")
        instance = Settings().model_dump(mode="json")[section_name]
        for name in annotation.model_fields:
            if name == "password":
                continue
            for doc_line in _field_doc(annotation, name).splitlines():
                lines.append(f"# {doc_line.strip()}")
            lines.append(f"# {name} = {_toml_value(instance[name])}")
        lines.append("")
    return "\n".join(lines)


@functools.cache
def _attribute_docs() -> dict[str, dict[str, str]]:
    """The docstrings written under the fields of this module's classes: class → field → text."""
    tree = ast.parse(Path(__file__).read_text(encoding="utf-8"))
    docs: dict[str, dict[str, str]] = {}
    for node in tree.body:
        if not isinstance(node, ast.ClassDef):
            continue
        fields = docs.setdefault(node.name, {})
        for field, after in zip(node.body, node.body[1:], strict=False):
            if (
                isinstance(field, ast.AnnAssign)
                and isinstance(field.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                fields[field.target.id] = inspect.cleandoc(after.value.value)
    return docs


def _field_doc(cls: type, name: str) -> str:
    """The docstring under field ``name`` of ``cls`` or of the class it inherits it from."""
    docs = _attribute_docs()
    for klass in cls.__mro__:
        if name in docs.get(klass.__name__, {}):
            return docs[klass.__name__][name]
    return ""


def _toml_value(value: object) -> str:
    if value is None:
        return '""'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    escaped = str(value).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'

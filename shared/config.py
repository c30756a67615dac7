"""Typed settings, parsed once at each entry point.

Precedence, lowest first: defaults, a TOML or YAML file (``--config`` or ``VISC_CONFIG``),
``VISC_*`` environment variables (nested with ``__``: ``VISC_STORE__BACKEND=s3``), and explicit
overrides from the command line. This module is the only place that reads ``os.environ``.

Every service uses :class:`Settings`, or a subclass that adds its own section, so one file can
configure the whole fleet: each service validates the sections it knows and ignores the others.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any, Literal, TypeVar, overload

import yaml
from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, model_validator
from pydantic_settings import BaseSettings, EnvSettingsSource, SettingsConfigDict

from shared.errors import ConfigError

ENV_PREFIX = "VISC_"
MiB = 1 << 20


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/visc``, else ``~/.local/share/visc``."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "visc"


class Section(BaseModel):
    """Base of every settings section: unknown keys are errors, values are validated on set."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class StoreSettings(Section):
    """Object store: ``file`` (default, under ``root``) or ``s3`` (any S3-compatible endpoint)."""

    backend: Literal["file", "s3"] = "file"
    root: Path | None = Field(None, description="file backend root; default DATA_DIR/store")
    s3_endpoint: str | None = Field(None, description="e.g. http://127.0.0.1:9000; None = AWS")
    s3_bucket: str = "visc"
    s3_region: str = "us-east-1"
    s3_access_key: SecretStr | None = None
    s3_secret_key: SecretStr | None = None
    s3_create_bucket: bool = Field(False, description="create the bucket when it is missing")
    multipart_threshold: int = Field(8 * MiB, ge=5 * MiB)
    part_size: int = Field(8 * MiB, ge=5 * MiB)
    connect_timeout_s: float = Field(5.0, gt=0)
    read_timeout_s: float = Field(60.0, gt=0)
    max_attempts: int = Field(3, ge=1)
    s3_conditional_writes: bool = Field(
        True, description="write-once by If-None-Match; off for servers without it (racy)"
    )
    s3_checksums: bool = Field(True, description="send S3 ChecksumSHA256 with every put")


class CatalogSettings(Section):
    """Catalog and job queue: ``sqlite:///PATH`` (default) or ``postgresql://...``."""

    url: str | None = Field(None, description="default sqlite:///DATA_DIR/catalog.sqlite")
    lease_s: float = Field(300.0, gt=0, description="labelling job lease")
    max_attempts: int = Field(3, ge=1, description="attempts before a job is failed")
    connect_timeout_s: float = Field(5.0, gt=0)


class RetrySettings(Section):
    """The one retry policy: exponential backoff with jitter, capped delay and total time."""

    initial_s: float = Field(0.2, gt=0)
    multiplier: float = Field(2.0, ge=1)
    max_delay_s: float = Field(10.0, gt=0)
    jitter: float = Field(0.5, ge=0, le=1, description="share of each delay drawn at random")
    max_time_s: float = Field(60.0, gt=0, description="give up after this long")
    max_attempts: int | None = Field(None, ge=1)


class ZenohSettings(Section):
    """How a process joins the Zenoh network."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = Field(default_factory=list, description="e.g. tcp/127.0.0.1:7447")
    listen: list[str] = Field(default_factory=list)
    scouting: bool = Field(False, description="multicast scouting; off so nothing joins by chance")
    config_file: Path | None = Field(None, description="a zenoh JSON5 config, applied first")
    request_timeout_s: float = Field(10.0, gt=0)
    user: str | None = Field(None, description="usrpwd authentication user (a router's ACL)")
    password: SecretStr | None = None
    tls_root_ca: Path | None = Field(None, description="CA that signed the router's certificate")
    tls_client_cert: Path | None = Field(None, description="mTLS: this node's certificate")
    tls_client_key: Path | None = None
    # Bounds on what the network can make a process hold (shared/transport/session.py). Each
    # applies to every session; set explicitly it wins over the Zenoh file (config_file), left
    # unset it yields to a value the file sets.
    accept_timeout_ms: int = Field(
        5000,
        ge=100,
        description="a new link must finish Zenoh's handshake within this or it is closed "
        "(so a silent connection holds a slot this long at most)",
    )
    accept_pending: int = Field(
        2048, ge=1, description="links in their handshake at once; any more are closed at once"
    )
    max_sessions: int = Field(1000, ge=1, description="Zenoh sessions (transports) at once")
    max_message_bytes: int = Field(
        9 * MiB,
        ge=64 * 1024,
        description="largest message a session reassembles; bigger ones are dropped unread "
        "(room for a federated update at ingest.fed_max_update_bytes, 8 MiB, plus headers)",
    )
    shared_memory: bool = Field(
        False,
        description="Zenoh's shared-memory transport between processes of one host; off, "
        "since a message it carries skips max_message_bytes",
    )


class Settings(BaseSettings):
    """Settings common to every VISC process."""

    model_config = SettingsConfigDict(extra="ignore", validate_assignment=True)

    data_dir: Path = Field(default_factory=default_data_dir)
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    log_format: Literal["text", "json"] = "text"
    store: StoreSettings = Field(default_factory=StoreSettings)
    catalog: CatalogSettings = Field(default_factory=CatalogSettings)
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    retry: RetrySettings = Field(default_factory=RetrySettings)

    @classmethod
    def settings_customise_sources(cls, settings_cls, init_settings, *_: Any, **__: Any):  # type: ignore[no-untyped-def]
        # load_settings() merges file, environment and overrides itself; validate only that.
        return (init_settings,)

    @model_validator(mode="after")
    def _derive_paths(self) -> Settings:
        data_dir = self.data_dir.expanduser()
        if self.store.root is None:
            self.store.root = data_dir / "store"
        if self.catalog.url is None:
            self.catalog.url = f"sqlite:///{data_dir / 'catalog.sqlite'}"
        return self


S = TypeVar("S", bound=Settings)


def _read_file(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"cannot read config file {path}: {err.strerror}") from err
    try:
        if path.suffix == ".toml":
            data: Any = tomllib.loads(text)
        elif path.suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text) or {}
        else:
            raise ConfigError(f"config file {path}: use a .toml, .yaml or .yml file")
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as err:
        raise ConfigError(f"config file {path} is not valid: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: the top level must be a table of sections")
    return data


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _environment(cls: type[Settings]) -> dict[str, Any]:
    source = EnvSettingsSource(
        cls, env_prefix=ENV_PREFIX, env_nested_delimiter="__", case_sensitive=False
    )
    return {k: v for k, v in source().items() if k != "config"}


@overload
def load_settings(
    cls: None = None, path: Path | None = None, overrides: dict[str, Any] | None = None
) -> Settings: ...
@overload
def load_settings(
    cls: type[S], path: Path | None = None, overrides: dict[str, Any] | None = None
) -> S: ...
def load_settings(
    cls: type[Settings] | None = None,
    path: Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> Settings:
    """Parse settings of type ``cls`` from file, environment and overrides, or raise ConfigError."""
    cls = cls or Settings
    if path is None and (env_path := os.environ.get(f"{ENV_PREFIX}CONFIG")):
        path = Path(env_path)
    data = _read_file(path) if path is not None else {}
    data = _merge(data, _environment(cls))
    data = _merge(data, overrides or {})
    try:
        return cls.model_validate(data)
    except ValidationError as err:
        where = f" (file {path})" if path else ""
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in err.errors()
        )
        raise ConfigError(f"invalid settings{where}: {problems}") from err


def environment_flag(name: str) -> str | None:
    """Read one ``VISC_``-prefixed variable that is not a setting (e.g. a test server URL)."""
    return os.environ.get(f"{ENV_PREFIX}{name}")


def child_environment(extra: dict[str, str]) -> dict[str, str]:
    """This process's environment plus ``extra``, for a child process (e.g. ``VISC_*`` settings)."""
    return {**os.environ, **extra}

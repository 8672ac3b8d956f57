"""Settings base shared by the services (pydantic-settings; one env prefix per service).

Each service subclasses :class:`ServiceSettings` in its own ``settings.py`` with its prefix, e.g.
``CNAV_MAPPING_HTTP_PORT``. The bus is configured once for all by ``CNAV_ZENOH_*``
(:class:`services.common.bus.BusSettings`); the robot name and API token are also shared
(``CNAV_ROBOT``, ``CNAV_API_TOKEN``) so that compose files set them once.
"""

from __future__ import annotations

import os
from typing import TypeVar

from pydantic import AliasChoices, Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from services.common.keys import validate_robot

LOOPBACK = "127.0.0.1"

# Default HTTP ports of the local topology (compose uses the same).
DEFAULT_PORTS: dict[str, int] = {"planner": 8000, "sim": 8001, "llm_parser": 8002, "perception": 8003,
                                 "mapping": 8004, "ros2": 8005}
DEFAULT_ZENOH_PORT = 7447


class ServiceSettings(BaseSettings):
    """Fields every service has. Subclasses set ``model_config = service_config("MAPPING")``."""

    model_config = SettingsConfigDict(env_prefix="CNAV_SERVICE_", extra="ignore")

    http_host: str = Field(default=LOOPBACK, description="HTTP bind address (loopback unless deployed)")
    http_port: int = Field(default=8000, ge=0, le=65535, description="HTTP port (0 = pick a free one)")
    robot: str = Field(default="robot0", validation_alias=AliasChoices("CNAV_ROBOT", "robot"),
                       description="Robot namespace this instance serves (cnav/{robot}/...)")
    api_token: str | None = Field(default=None, validation_alias=AliasChoices("CNAV_API_TOKEN", "api_token"),
                                  description="Bearer token required by mutating routes when set")
    require_token: bool = Field(default=False, validation_alias=AliasChoices("CNAV_REQUIRE_TOKEN", "require_token"),
                                description="Refuse to start without an api_token (deployments)")
    max_body_bytes: int = Field(default=16 * 1024 * 1024, gt=0, description="Largest HTTP request body, bytes")
    log_level: str = Field(default="INFO", validation_alias=AliasChoices("CNAV_LOG_LEVEL", "log_level"))

    @field_validator("robot")
    @classmethod
    def _robot(cls, v: str) -> str:
        return validate_robot(v)

    @model_validator(mode="after")
    def _token(self) -> "ServiceSettings":
        if self.require_token and not (self.api_token and len(self.api_token) >= 16):
            raise ValueError("CNAV_REQUIRE_TOKEN is set but CNAV_API_TOKEN is missing or shorter than 16 chars")
        return self


def service_config(prefix: str) -> SettingsConfigDict:
    """The settings config of one service: env prefix ``CNAV_{PREFIX}_``."""
    return SettingsConfigDict(env_prefix=f"CNAV_{prefix.upper()}_", extra="ignore", populate_by_name=True)


class SettingsError(ValueError):
    """Settings from the environment that do not validate; the message is one line naming each variable."""


def _env_names(cls: type[BaseSettings], field: str) -> list[str]:
    """The environment variables that can set ``field`` of ``cls``, in pydantic-settings' precedence."""
    info = cls.model_fields.get(field)
    if info is None:    # the error names an alias, not the field
        for name, f in cls.model_fields.items():
            if isinstance(f.validation_alias, AliasChoices) and field in f.validation_alias.choices:
                info, field = f, name
                break
    if info is not None and isinstance(info.validation_alias, AliasChoices):
        return [c.upper() for c in info.validation_alias.choices if isinstance(c, str)]
    if info is not None and isinstance(info.validation_alias, str):
        return [info.validation_alias.upper()]
    return [f"{cls.model_config.get('env_prefix', '')}{field}".upper()]


def describe_settings_error(exc: ValidationError, cls: type[BaseSettings]) -> str:
    """One line for a settings ValidationError: each failing variable as the user set it
    (``CNAV_PERCEPTION_SIM_PROFILE='bogus': Input should be 'clean' or 'realistic'``)."""
    env = {k.upper(): v for k, v in os.environ.items()}
    parts = []
    for err in exc.errors():
        loc = err.get("loc") or ()
        msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
        if not loc:
            parts.append(msg)
            continue
        names = _env_names(cls, str(loc[0]))
        # Several variables can set one field (CNAV_SIM_SENSOR_PROFILE, CNAV_PERCEPTION_SIM_PROFILE):
        # name the one that holds the rejected value, not the first alias.
        bad = err.get("input")
        set_ = [n for n in names if n in env]
        name = next((n for n in set_ if env[n] == bad), set_[0] if set_ else names[0])
        where = ".".join(str(p) for p in loc[1:])
        shown = f"{name}={env[name]!r}" if name in env else name
        parts.append(f"{shown}{f' ({where})' if where else ''}: {msg}")
    return "; ".join(parts)


S = TypeVar("S", bound=BaseSettings)


def load_settings(cls: type[S]) -> S:
    """``cls()`` from the environment; :class:`SettingsError` (one line) instead of pydantic's report."""
    try:
        return cls()
    except ValidationError as exc:
        raise SettingsError(describe_settings_error(exc, cls)) from None

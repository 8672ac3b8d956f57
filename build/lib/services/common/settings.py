"""Settings base shared by the services (pydantic-settings; one env prefix per service).

Each service subclasses :class:`ServiceSettings` in its own ``settings.py`` with its prefix, e.g.
``CNAV_MAPPING_HTTP_PORT``. The bus is configured once for all by ``CNAV_ZENOH_*``
(:class:`services.common.bus.BusSettings`); the robot name and API token are also shared
(``CNAV_ROBOT``, ``CNAV_API_TOKEN``) so that compose files set them once.
"""

from __future__ import annotations

from pydantic import AliasChoices, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from services.common.keys import validate_robot

LOOPBACK = "127.0.0.1"

# Default HTTP ports of the local topology (compose uses the same).
DEFAULT_PORTS: dict[str, int] = {"planner": 8000, "sim": 8001, "llm_parser": 8002, "perception": 8003,
                                 "mapping": 8004}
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

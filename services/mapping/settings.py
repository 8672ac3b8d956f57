"""Settings of the mapping service (environment prefix ``CNAV_MAPPING_``)."""

from __future__ import annotations

from pydantic import Field

from services.common.settings import ServiceSettings, service_config


class Settings(ServiceSettings):
    model_config = service_config("MAPPING")

    http_port: int = Field(default=8004, ge=0, le=65535, description="HTTP port")

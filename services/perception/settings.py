"""Settings of the perception service (environment prefix ``CNAV_PERCEPTION_``)."""

from __future__ import annotations

from pydantic import Field

from services.common.settings import ServiceSettings, service_config


class Settings(ServiceSettings):
    model_config = service_config("PERCEPTION")

    http_port: int = Field(default=8003, ge=0, le=65535, description="HTTP port")

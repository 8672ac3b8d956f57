"""Settings of the sim service (environment prefix ``CNAV_SIM_``)."""

from __future__ import annotations

from pydantic import Field

from services.common.settings import ServiceSettings, service_config


class Settings(ServiceSettings):
    model_config = service_config("SIM")

    http_port: int = Field(default=8001, ge=0, le=65535, description="HTTP port")

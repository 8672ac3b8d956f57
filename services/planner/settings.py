"""Settings of the planner service (environment prefix ``CNAV_PLANNER_``)."""

from __future__ import annotations

from pydantic import Field

from services.common.settings import ServiceSettings, service_config


class Settings(ServiceSettings):
    model_config = service_config("PLANNER")

    http_port: int = Field(default=8000, ge=0, le=65535, description="HTTP port")

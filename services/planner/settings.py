"""Settings of the planner service (environment prefix ``CNAV_PLANNER_``)."""

from __future__ import annotations

from pydantic import AliasChoices, Field

from services.common.settings import ServiceSettings, service_config


class Settings(ServiceSettings):
    model_config = service_config("PLANNER")

    http_port: int = Field(default=8000, ge=0, le=65535, description="HTTP port")
    parser_url: str = Field(default="http://127.0.0.1:8002",
                            validation_alias=AliasChoices("CNAV_LLM_PARSER_URL", "parser_url"),
                            description="Base URL of the goal parser service (shared name with the launcher)")

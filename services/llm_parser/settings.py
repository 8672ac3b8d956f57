"""Settings of the llm_parser service (environment prefix ``CNAV_LLM_PARSER_``)."""

from __future__ import annotations

from pydantic import Field

from services.common.settings import ServiceSettings, service_config


class Settings(ServiceSettings):
    model_config = service_config("LLM_PARSER")

    http_port: int = Field(default=8002, ge=0, le=65535, description="HTTP port")

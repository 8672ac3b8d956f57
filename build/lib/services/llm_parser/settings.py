"""Settings of the llm_parser service (environment prefix ``CNAV_LLM_PARSER_``)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from services.common.settings import ServiceSettings, service_config


class Settings(ServiceSettings):
    model_config = service_config("LLM_PARSER")

    http_port: int = Field(default=8002, ge=0, le=65535, description="HTTP port")
    backend: Literal["rules", "llm"] = Field(default="rules", description="Default parser backend")
    connect_bus: bool = Field(default=True, description="Open a Zenoh session (liveliness token) at start")
    preload: bool = Field(default=True, description="Load the spaCy pipeline at start, not on first parse")
    cache_size: int = Field(default=1024, ge=0, le=1_000_000, description="Parsed goals kept (LRU), entries")

    # llm backend: any OpenAI-compatible chat endpoint (vLLM, Ollama, llama.cpp server).
    llm_url: str = Field(default="http://127.0.0.1:11434/v1",
                         description="Base URL of the OpenAI-compatible API (the part before /chat/completions)")
    llm_model: str = Field(default="gpt-oss:20b", min_length=1, description="Model name sent to the endpoint")
    llm_api_key: str | None = Field(default=None, description="Bearer key for the endpoint, if it needs one")
    llm_timeout_s: float = Field(default=30.0, gt=0, le=600, description="Timeout of one chat call, s")
    llm_max_tokens: int = Field(default=512, ge=16, le=8192, description="Completion budget of one step, tokens")
    llm_temperature: float = Field(default=0.0, ge=0.0, le=2.0)
    llm_response_format: Literal["json_schema", "json_object", "none"] = Field(
        default="json_schema",
        description="Constrain replies: json_schema (OpenAI/vLLM/llama.cpp), json_object, or none; "
                    "json_schema falls back to json_object when the server refuses it")

    @field_validator("llm_url")
    @classmethod
    def _url(cls, v: str) -> str:
        if not v.startswith(("http://", "https://")):
            raise ValueError("llm_url must start with http:// or https://")
        return v.rstrip("/")

"""Wiring of the llm_parser service: HTTP routes and the liveliness token (domain code lives in
sibling modules).

Routes: ``POST /parse`` ({text, target?, intrinsic_text?, extrinsic_text?, backend?} -> ParsedGoal),
``GET /health``, ``GET /metrics``.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Literal

from fastapi import Depends, FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, StrictStr, ValidationError

from services.common.bus import BusSettings
from services.common.http import ServiceState, create_app, require_token, serve
from services.common.messages import ParsedGoal
from services.common.runtime import configure_logging, open_service_bus
from services.llm_parser import nlp
from services.llm_parser.goal_text import MAX_TEXT_CHARS, GoalText, GoalTextError
from services.llm_parser.parser import GoalParser
from services.llm_parser.settings import Settings

SERVICE = "llm_parser"
log = logging.getLogger(__name__)


class ParseRequest(BaseModel):
    """Body of ``POST /parse``. Either ``text`` or ``intrinsic_text``/``extrinsic_text`` (or both)."""

    model_config = ConfigDict(extra="forbid")

    text: StrictStr | None = Field(default=None, max_length=MAX_TEXT_CHARS, description="Full goal caption")
    target: StrictStr | None = Field(default=None, max_length=128, description="Target category; inferred if absent")
    intrinsic_text: StrictStr | None = Field(default=None, max_length=MAX_TEXT_CHARS)
    extrinsic_text: StrictStr | None = Field(default=None, max_length=MAX_TEXT_CHARS)
    backend: Literal["rules", "llm"] | None = Field(default=None, description="Override the default backend")


def build_app(settings: Settings | None = None, bus_settings: BusSettings | None = None) -> FastAPI:
    settings = settings or Settings()
    state = ServiceState(SERVICE)
    parser = GoalParser(settings)
    state.checks["nlp"] = lambda: nlp.loaded() or not settings.preload
    state.details["default_backend"] = lambda: settings.backend
    state.details["llm_endpoint"] = lambda: f"{settings.llm_url} ({settings.llm_model})"
    state.details["parses"] = lambda: str(parser.stats)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        bus = open_service_bus(state, SERVICE, settings.robot, bus_settings) if settings.connect_bus else None
        app.state.bus = bus
        if settings.preload:
            # Load spaCy off the event loop so /health answers "starting" meanwhile.
            await asyncio.get_running_loop().run_in_executor(None, nlp.fast_pipeline)
        try:
            yield
        finally:
            if bus is not None:
                bus.close()

    app = create_app(settings, state, lifespan)
    app.state.parser = parser

    @app.post("/parse", response_model=ParsedGoal, tags=["parser"], dependencies=[Depends(require_token)],
              openapi_extra={"requestBody": {"required": True, "content": {
                  "application/json": {"schema": ParseRequest.model_json_schema()}}}})
    async def parse(request: Request) -> JSONResponse:
        # The body is decoded here rather than by FastAPI so that non-UTF-8 bytes and bad JSON get a
        # 422 naming the problem instead of a bare 400.
        raw = await request.body()
        try:
            # surrogateescape keeps undecodable bytes visible so the field holding them can be named.
            body = json.loads(raw.decode("utf-8", errors="surrogateescape"))
        except json.JSONDecodeError as exc:
            return _unprocessable("body", f"body: invalid JSON ({exc.msg})")
        if isinstance(body, dict):
            for name, value in body.items():
                if isinstance(value, str) and any("\udc80" <= ch <= "\udcff" for ch in value):
                    return _unprocessable(str(name), f"{name}: not valid UTF-8")
        try:
            req = ParseRequest.model_validate(body)
        except ValidationError as exc:
            errs = exc.errors()
            fields = [".".join(str(p) for p in e["loc"]) or "body" for e in errs]
            return _unprocessable(fields, "; ".join(f"{f}: {e['msg']}" for f, e in zip(fields, errs)))
        try:
            goal = GoalText.build(text=req.text, target=req.target, intrinsic_text=req.intrinsic_text,
                                  extrinsic_text=req.extrinsic_text)
            out = await run_in_threadpool(parser.parse, goal, req.backend)
        except GoalTextError as exc:
            return _unprocessable(exc.field, str(exc))
        return JSONResponse(out.model_dump(mode="json"))

    return app


def _unprocessable(fields: str | list[str], detail: str) -> JSONResponse:
    return JSONResponse({"detail": detail, "fields": [fields] if isinstance(fields, str) else fields},
                        status_code=422)


def main(settings: Settings | None = None) -> None:
    settings = settings or Settings()
    configure_logging(settings.log_level)
    serve(build_app(settings), settings)

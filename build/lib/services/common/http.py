"""FastAPI app factory shared by every service: ``/health``, ``/metrics``, body limits, bearer auth.

Routes stay thin: they translate HTTP to domain calls. Each service builds its app with
:func:`create_app` and adds its own routers.
"""

from __future__ import annotations

import hmac
import logging
import time
from contextlib import asynccontextmanager
from typing import Any, AsyncIterator, Callable

import uvicorn
from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST, Counter, Histogram, generate_latest

from services.common.messages import Health
from services.common.settings import ServiceSettings

log = logging.getLogger(__name__)

HTTP_REQUESTS = Counter("cnav_http_requests_total", "HTTP requests", ["service", "route", "code"])
HTTP_LATENCY = Histogram("cnav_http_request_seconds", "HTTP request latency", ["service", "route"])

HealthFn = Callable[[], dict[str, bool]]


class ServiceState:
    """What ``/health`` reports: named readiness checks plus free-form details."""

    def __init__(self, service: str):
        self.service = service
        self.started_s = time.monotonic()
        self.checks: dict[str, Callable[[], bool]] = {}
        self.details: dict[str, Callable[[], str]] = {}
        self.degraded_reason: Callable[[], str | None] = lambda: None

    def health(self) -> Health:
        results = {}
        for name, fn in self.checks.items():
            try:
                results[name] = bool(fn())
            except Exception:  # a failing probe means not ready, never a 500
                results[name] = False
        details = {}
        for name, fn in self.details.items():
            try:
                details[name] = str(fn())
            except Exception as exc:
                details[name] = f"error: {exc}"
        ready = all(results.values())
        degraded = self.degraded_reason()
        if degraded:
            details["degraded"] = degraded
        status = "degraded" if degraded else ("ok" if ready else "starting")
        return Health(service=self.service, status=status, ready=ready, checks=results, details=details,
                      uptime_s=time.monotonic() - self.started_s)


def _first_error(exc: RequestValidationError) -> dict[str, Any]:
    errs = exc.errors()
    fields = [".".join(str(p) for p in e.get("loc", ()) if p != "body") or "body" for e in errs]
    msg = "; ".join(f"{f}: {e.get('msg')}" for f, e in zip(fields, errs))
    return {"detail": msg, "fields": fields}


def create_app(settings: ServiceSettings, state: ServiceState,
               lifespan: Callable[[FastAPI], Any] | None = None, title: str | None = None) -> FastAPI:
    """An app with ``/health`` (200 when ready, 503 otherwise), ``/metrics`` and request limits."""

    @asynccontextmanager
    async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
        if lifespan is None:
            yield
        else:
            async with lifespan(app):
                yield

    app = FastAPI(title=title or f"contextnav {state.service}", version="0.1.0", lifespan=_lifespan)
    app.state.settings = settings
    app.state.service = state

    @app.middleware("http")
    async def _limits_and_metrics(request: Request, call_next: Callable) -> Any:
        t0 = time.perf_counter()
        declared = request.headers.get("content-length")
        if declared is not None:
            try:
                too_big = int(declared) > settings.max_body_bytes
            except ValueError:
                return JSONResponse({"detail": "content-length: not an integer"}, status_code=400)
            if too_big:
                return JSONResponse({"detail": f"body: larger than {settings.max_body_bytes} bytes"},
                                    status_code=413)
        response = await call_next(request)
        route = request.scope.get("route")
        path = getattr(route, "path", "unmatched")
        HTTP_REQUESTS.labels(state.service, path, str(response.status_code)).inc()
        HTTP_LATENCY.labels(state.service, path).observe(time.perf_counter() - t0)
        return response

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(_first_error(exc), status_code=422)

    @app.get("/health", response_model=Health, tags=["ops"])
    def health() -> JSONResponse:
        h = state.health()
        return JSONResponse(h.model_dump(mode="json"), status_code=200 if h.ready else 503)

    @app.get("/metrics", response_class=PlainTextResponse, tags=["ops"])
    def metrics() -> PlainTextResponse:
        return PlainTextResponse(generate_latest().decode(), media_type=CONTENT_TYPE_LATEST)

    return app


_bearer = HTTPBearer(auto_error=False)


def require_token(request: Request, creds: HTTPAuthorizationCredentials | None = Depends(_bearer)) -> None:
    """Dependency for mutating routes: 401 unless the configured bearer token is presented."""
    token = request.app.state.settings.api_token
    if not token:
        return
    if creds is None or creds.scheme.lower() != "bearer" or not hmac.compare_digest(creds.credentials, token):
        raise HTTPException(status_code=401, detail="authorization: bearer token required",
                            headers={"WWW-Authenticate": "Bearer"})


def serve(app: FastAPI, settings: ServiceSettings) -> None:
    """Run the app with uvicorn on the configured address until SIGINT/SIGTERM."""
    uvicorn.run(app, host=settings.http_host, port=settings.http_port, log_level=settings.log_level.lower(),
                access_log=False, timeout_graceful_shutdown=3)

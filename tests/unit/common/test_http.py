from __future__ import annotations

from fastapi import Depends
from fastapi.testclient import TestClient
from pydantic import BaseModel, Field

from services.common.http import ServiceState, create_app, require_token
from services.common.settings import ServiceSettings


class Body(BaseModel):
    text: str = Field(min_length=1, max_length=20)


def _app(token: str | None = None, max_body: int = 1024):
    state = ServiceState("demo")
    ready = {"v": False}
    state.checks["bus"] = lambda: ready["v"]
    state.checks["broken"] = lambda: True
    app = create_app(ServiceSettings(api_token=token, max_body_bytes=max_body), state)

    @app.post("/things", dependencies=[Depends(require_token)])
    def make(body: Body) -> dict:
        return {"ok": body.text}

    return app, ready, state


def test_health_ready_and_not_ready():
    app, ready, state = _app()
    with TestClient(app) as c:
        r = c.get("/health")
        assert r.status_code == 503 and r.json()["ready"] is False and r.json()["checks"]["bus"] is False
        ready["v"] = True
        r = c.get("/health")
        assert r.status_code == 200 and r.json()["status"] == "ok"

        def boom() -> bool:
            raise RuntimeError("probe failed")
        state.checks["broken"] = boom
        assert c.get("/health").status_code == 503


def test_metrics_prometheus_text():
    app, _, _ = _app()
    with TestClient(app) as c:
        c.get("/health")
        r = c.get("/metrics")
        assert r.status_code == 200 and "cnav_http_requests_total" in r.text
        assert r.headers["content-type"].startswith("text/plain")


def test_validation_names_field_and_body_limit():
    app, _, _ = _app(max_body=100)
    with TestClient(app) as c:
        r = c.post("/things", json={"text": ""})
        assert r.status_code == 422 and "text" in r.json()["detail"] and r.json()["fields"] == ["text"]
        r = c.post("/things", json={"txt": "a"})
        assert r.status_code == 422 and "text" in r.json()["detail"]
        r = c.post("/things", content=b"x" * 500, headers={"content-type": "application/json"})
        assert r.status_code == 413 and "body" in r.json()["detail"]
        assert c.post("/things", json={"text": "fine"}).json() == {"ok": "fine"}


def test_bearer_token_on_mutating_routes():
    app, _, _ = _app(token="s3cret-token-0123456789")
    with TestClient(app) as c:
        assert c.post("/things", json={"text": "a"}).status_code == 401
        assert c.post("/things", json={"text": "a"}, headers={"Authorization": "Bearer wrong"}).status_code == 401
        r = c.post("/things", json={"text": "a"}, headers={"Authorization": "Bearer s3cret-token-0123456789"})
        assert r.status_code == 200
        assert c.get("/health").status_code in (200, 503)  # read routes need no token

"""Every service's HTTP API: bearer token on mutating routes, and a schemathesis fuzz of every route
(no 5xx, the service keeps serving, rejects are counted in /metrics)."""

from __future__ import annotations

import importlib
import re

import hypothesis
import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from services.common.bus import BusSettings

pytestmark = pytest.mark.timeout(600)
TOKEN = "test-token-0123456789abcdef"
SERVICES = ("sim", "llm_parser", "perception", "mapping", "planner")
# Routes that change state and so need the token when one is configured.
MUTATING = {
    "sim": [("post", "/episodes/{episode_id}/start"), ("post", "/episodes/{episode_id}/frame")],
    "planner": [("post", "/goals"), ("delete", "/goals/{goal_id}")],
}


def _lone_peer() -> BusSettings:
    """A Zenoh peer that neither listens nor connects: the services start without a network."""
    return BusSettings(mode="peer", listen=[], connect=[])


def _app(service: str, token: str | None):
    mod = importlib.import_module(f"services.{service}.service")
    settings_cls = importlib.import_module(f"services.{service}.settings").Settings
    kwargs = {}
    if service == "planner":
        parser = importlib.import_module("services.llm_parser.service")
        kwargs["parser_client"] = TestClient(parser.build_app(bus_settings=_lone_peer()))
        kwargs["parser_client"].__enter__()
    app = mod.build_app(settings_cls(api_token=token), _lone_peer(), **kwargs)
    return app, kwargs.get("parser_client")


@pytest.mark.parametrize("service", sorted(MUTATING))
def test_mutating_routes_need_the_token(service):
    app, extra = _app(service, TOKEN)
    try:
        with TestClient(app) as c:
            paths = app.openapi()["paths"]
            for method, path in MUTATING[service]:
                assert method in paths.get(path, {}), f"{service}: {method.upper()} {path} not in the API"
                url = re.sub(r"\{[^}]+\}", "x", path)
                r = c.request(method, url, json={})
                assert r.status_code == 401, f"{method.upper()} {url} without token: {r.status_code}"
                r = c.request(method, url, json={}, headers={"Authorization": "Bearer wrong-token"})
                assert r.status_code == 401
                r = c.request(method, url, json={}, headers={"Authorization": f"Bearer {TOKEN}"})
                assert r.status_code != 401, f"{method.upper()} {url} with token still 401"
            # Read routes stay open (200: a lone peer is a working bus, so every service is ready).
            assert c.get("/health").status_code == 200
    finally:
        if extra is not None:
            extra.__exit__(None, None, None)


def _client_errors(metrics: str, service: str) -> float:
    """The service's 4xx responses counted in ``cnav_http_requests_total``, all routes."""
    # Greedy up to the value: route labels hold braces ("/episodes/{episode_id}").
    pattern = r'^cnav_http_requests_total\{(.*)\} ([0-9.e+]+)$'
    return sum(float(v) for labels, v in re.findall(pattern, metrics, re.M)
               if f'service="{service}"' in labels and re.search(r'code="4\d\d"', labels))


@pytest.mark.parametrize("service", SERVICES)
def test_fuzz_every_route_no_5xx(service):
    app, extra = _app(service, None)
    try:
        with TestClient(app) as client:
            schema = schemathesis.openapi.from_asgi("/openapi.json", app)
            failures: list[str] = []
            n_ops = 0
            rejected = [0]      # 4xx answers the fuzz got
            before = _client_errors(client.get("/metrics").text, service)
            for result in schema.get_all_operations():
                op = result.ok()
                n_ops += 1
                strategy = op.as_strategy()

                @settings(max_examples=15, deadline=None, database=None,
                          suppress_health_check=list(HealthCheck), phases=[hypothesis.Phase.generate])
                @hypothesis.given(case=strategy)
                def fuzz(case) -> None:
                    kwargs = case.as_transport_kwargs()
                    kwargs.pop("base_url", None)
                    method = kwargs.pop("method")
                    url = kwargs.pop("url")
                    allowed = {"headers", "params", "json", "content", "files", "data"}
                    r = client.request(method, url, **{k: v for k, v in kwargs.items() if k in allowed})
                    if r.status_code >= 500:
                        failures.append(f"{method} {url} -> {r.status_code}: {r.text[:200]}")
                    rejected[0] += 400 <= r.status_code < 500

                fuzz()
            assert n_ops >= 2
            assert not failures, f"{service}: {len(failures)} server errors, first: {failures[0]}"
            assert client.get("/health").status_code == 200, "service stopped serving after the fuzz"
            # Rejects are counted: exactly the 4xx answers the fuzz got, for this service.
            assert rejected[0] > 0, f"{service}: the fuzz never sent a request the service had to reject"
            assert _client_errors(client.get("/metrics").text, service) - before == rejected[0]
    finally:
        if extra is not None:
            extra.__exit__(None, None, None)

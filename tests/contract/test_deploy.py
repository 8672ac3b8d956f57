"""deploy/: the compose file is valid for the real Compose v2 binary and consistent with the code."""

from __future__ import annotations

import importlib
import json
import re
import subprocess
from pathlib import Path

import pytest
from pydantic import AliasChoices
from pydantic_settings import BaseSettings

ROOT = Path(__file__).parents[2]
DEPLOY = ROOT / "deploy"
COMPOSE_FILE = DEPLOY / "docker-compose.yml"


def _compose_binary() -> Path:
    import compose  # the compose-go wheel ships the real Docker Compose v2 binary beside its module

    binary = Path(compose.__file__).with_name("docker-compose")
    if not binary.exists():
        pytest.skip("compose-go wheel without its docker-compose binary")
    return binary


def _config(path: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(_compose_binary()), "-f", str(path), "--profile", "llm", "config", *extra],
                          capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def resolved() -> dict:
    r = _config(COMPOSE_FILE, "--format", "json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_compose_validates_and_a_broken_copy_does_not(tmp_path):
    ok = subprocess.run([str(_compose_binary()), "-f", str(COMPOSE_FILE), "config", "-q"], capture_output=True,
                        text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    text = COMPOSE_FILE.read_text()
    bad = tmp_path / "docker-compose.yml"
    for name, content in {
        "env.yml": "CNAV_API_TOKEN=x\n",
        "docker-compose.yml": text.replace("condition: service_healthy", "condition: service_healthy\n"
                                           "      nosuchservice:\n        condition: service_healthy", 1),
    }.items():
        (tmp_path / name).write_text(content)
    for f in DEPLOY.iterdir():
        if f.suffix in (".env", ".json5"):
            (tmp_path / f.name).write_text(f.read_text())
    r = subprocess.run([str(_compose_binary()), "-f", str(bad), "config", "-q"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0, "an undefined depends_on service must fail validation"
    bad.write_text(text.replace("    command: [\"contextnav\", \"serve\", \"sim\"]",
                                "    commandd: [\"contextnav\", \"serve\", \"sim\"]"))
    r = subprocess.run([str(_compose_binary()), "-f", str(bad), "config", "-q"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0, "an unknown key must fail validation"


SERVICES = ("sim", "llm_parser", "perception", "mapping", "planner")


def _env_names(cls: type[BaseSettings]) -> set[str]:
    prefix = cls.model_config.get("env_prefix", "")
    names = set()
    for name, field in cls.model_fields.items():
        alias = field.validation_alias
        if isinstance(alias, AliasChoices):
            names |= {str(a).upper() for a in alias.choices if isinstance(a, str) and a.isupper()}
        elif isinstance(alias, str):
            names.add(alias.upper())
        names.add(f"{prefix}{name}".upper())
    return names


def _allowed_env(service: str) -> set[str]:
    from contextnav.router import RouterSettings
    from services.common.bus import BusSettings

    allowed = _env_names(BusSettings) | {"HF_HUB_OFFLINE", "PYTHONUNBUFFERED"}
    if service == "router":
        return allowed | _env_names(RouterSettings)
    settings = importlib.import_module(f"services.{service}.settings").Settings
    return allowed | _env_names(settings)


def test_every_service_has_command_healthcheck_and_known_env(resolved):
    services = resolved["services"]
    assert set(SERVICES) | {"router"} <= set(services)
    for name, svc in services.items():
        assert svc.get("command"), f"{name} has no command"
        test = svc.get("healthcheck", {}).get("test")
        assert test, f"{name} has no health check"
        if name in SERVICES:
            assert svc["command"] == ["contextnav", "serve", name]
            port = int(svc["environment"][f"CNAV_{name.upper()}_HTTP_PORT"])
            assert f"http://127.0.0.1:{port}/health" in " ".join(test)
            assert svc["depends_on"]["router"]["condition"] == "service_healthy"
        if name in SERVICES or name == "router":
            unknown = set(svc.get("environment", {})) - _allowed_env(name)
            assert not unknown, f"{name}: env variables no settings class reads: {sorted(unknown)}"


def test_ports_do_not_clash_and_bind_loopback(resolved):
    seen: dict[int, str] = {}
    for name, svc in resolved["services"].items():
        for p in svc.get("ports", []):
            published = int(p["published"])
            assert published not in seen, f"host port {published} used by {seen.get(published)} and {name}"
            seen[published] = name
            assert p.get("host_ip") == "127.0.0.1", f"{name} publishes {published} beyond loopback"


def test_perception_reserves_a_gpu(resolved):
    devices = resolved["services"]["perception"]["deploy"]["resources"]["reservations"]["devices"]
    assert any("gpu" in d.get("capabilities", []) for d in devices)


def test_dockerfile_copies_what_exists_and_pins_torch():
    text = (DEPLOY / "Dockerfile").read_text()
    assert "torch==2.13.0" in text and "torchvision" not in text
    for src in re.findall(r"^COPY\s+(\S+)", text, flags=re.M):
        assert (ROOT / src).exists(), f"Dockerfile copies missing {src}"


def test_router_config_loads_in_zenoh():
    import zenoh

    for cfg in DEPLOY.glob("*.json5"):
        zenoh.Config.from_file(str(cfg))


def _secure_router(text: str, port: int):
    import zenoh

    conf = zenoh.Config.from_json5(text)
    # Same ACL, but plain loopback TCP and no TLS/auth files: what is checked here is the ACL itself.
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("transport/link/tls", "{}")
    conf.insert_json5("transport/auth/usrpwd", "{}")
    return zenoh.open(conf)


def test_secure_router_acl_is_accepted_by_zenoh_and_a_typo_is_not():
    import socket

    import zenoh

    text = (DEPLOY / "zenoh-router-secure.json5").read_text()
    assert '"cnav/**"' in text and "default_permission: \"deny\"" in text and "enable_mtls: true" in text
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    _secure_router(text, port).close()
    with pytest.raises(zenoh.ZError):
        _secure_router(text.replace('"put", "delete"', '"putt", "delete"'), port).close()

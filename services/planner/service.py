"""Wiring of the planner service: Zenoh keys and HTTP routes (domain code lives in sibling modules)."""

from __future__ import annotations

from contextlib import asynccontextmanager
from typing import AsyncIterator

from fastapi import FastAPI

from services.common.bus import BusSettings
from services.common.http import ServiceState, create_app, serve
from services.common.runtime import configure_logging, open_service_bus
from services.planner.settings import Settings

SERVICE = "planner"


def build_app(settings: Settings | None = None, bus_settings: BusSettings | None = None) -> FastAPI:
    settings = settings or Settings()
    state = ServiceState(SERVICE)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        bus = open_service_bus(state, SERVICE, settings.robot, bus_settings)
        app.state.bus = bus
        try:
            yield
        finally:
            bus.close()

    return create_app(settings, state, lifespan)


def main(settings: Settings | None = None) -> None:
    settings = settings or Settings()
    configure_logging(settings.log_level)
    serve(build_app(settings), settings)

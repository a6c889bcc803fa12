"""The ROS 2 router a test's robotd and mock base meet on (rmw_zenohd's stand-in, on a free
loopback port): a pytest fixture shared by the ROS 2 test modules (`from ros2_router import router`)."""

from __future__ import annotations

import pytest
import zenoh
from helpers import PortTaken, on_free_port

from robotd.telemetry.bus import BusError
from robotd_adapters.ros2_base import start_router


@pytest.fixture
def router():  # noqa: ANN201 — yields the router's endpoint
    def start(port: int) -> zenoh.Session:
        try:
            return start_router(f"tcp/127.0.0.1:{port}")
        except BusError as e:
            raise PortTaken from e

    port, r = on_free_port(start)
    try:
        yield f"tcp/127.0.0.1:{port}"
    finally:
        r.close()

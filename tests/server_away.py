"""A mission whose mocap server goes away and comes back (a new one on the same port): shared by
the NatNet and QTM reconnect tests, which differ only in the emulated server and the config."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from robotd.daemon import assemble as runtime
from robotd.runtime.clock import ScaledClock

AWAY = (1.0, 2.0)  # s of mission clock: the server goes at the first, a new one answers at the second


def run_with_server_away(make_server: Callable, port_of: Callable, config_for: Callable,
                         away: tuple[float, float] = AWAY):  # noqa: ANN201 — (ControlLoop, gone_at, back_at)
    """``make_server(truth, (host, port), clock)`` → an emulator with start/run/close streaming
    ``truth()``; ``port_of(server)`` the port a source connects to; ``config_for(port)`` the Config
    of the mission (sim robot behind it). The loop is built by the daemon's composition, so the
    source under test is the one a real run opens."""
    state: dict = {}

    async def main():  # noqa: ANN202
        clock = ScaledClock()
        em = make_server(lambda: state["robot"].pose(), ("127.0.0.1", 0), clock)
        await em.start()
        port = port_of(em)
        lp = runtime.build(config_for(port), clock=clock)
        state["robot"] = lp.sink.robot

        async def serve() -> None:
            nonlocal em
            await em.run(clock, 100.0, away[0])
            em.close()  # the server is gone: connections cut, nothing answering
            state["gone_at"] = clock.now()
            await clock.sleep_until(away[1])
            em = make_server(lambda: state["robot"].pose(), ("127.0.0.1", port), clock)
            await em.start()
            state["back_at"] = clock.now()
            try:
                await em.run(clock, 100.0)
            finally:
                em.close()

        task = asyncio.ensure_future(serve())
        try:
            await lp.run()
        finally:
            task.cancel()
        return lp

    lp = asyncio.run(main())
    return lp, state["gone_at"], state["back_at"]


def first_stop_after(lp, gone: float, back: float) -> float:  # noqa: ANN001 — a ControlLoop
    """When the wheels were first stopped after the server went; asserts none was commanded to move
    between that stop and the server's return."""
    calls = lp.sink.calls
    first_stop = min(t for t, k, *_ in calls if k == "stop" and t > gone)
    assert not [t for t, k, *_ in calls if k == "send" and first_stop < t < back], "wheels held while away"
    return first_stop

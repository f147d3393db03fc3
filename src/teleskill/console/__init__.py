"""The operator's live console: hub (control loop side), web server, demo feeder.

The control loop needs only :class:`ConsoleHub` (pure Python). :func:`serve_console` (Starlette +
uvicorn) is imported on first use, so importing this package pulls in no web libraries::

    hub = ConsoleHub()
    console = serve_console(hub)          # http://127.0.0.1:8765/ ; console.stop() at the end
    ...every tick: if hub.paused: robot.speed_j(zeros) ...; hub.publish_tick(...)
"""

from __future__ import annotations

from typing import Any

from teleskill.console.hub import CONTROLLERS, EVENT_KINDS, ConsoleHub, Frame, Subscription

__all__ = [
    "CONTROLLERS",
    "EVENT_KINDS",
    "ConsoleHub",
    "ConsoleServer",
    "Frame",
    "Subscription",
    "generate_token",
    "serve_console",
]


def __getattr__(name: str) -> Any:
    if name in ("serve_console", "ConsoleServer", "generate_token"):
        from teleskill.console import server

        return getattr(server, name)
    raise AttributeError(f"module 'teleskill.console' has no attribute {name!r}")

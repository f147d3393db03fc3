"""A minimal headless-Chromium driver over the Chrome DevTools protocol, to test and screenshot the console.

Needs Debian's ``chromium`` (``apt-get install -y chromium``; ``make browser-deps`` does it when missing)
and the ``websocket-client`` package (the ``dev`` extra). Everything stays on this machine: the browser
listens for DevTools on a loopback port it picks (read from ``DevToolsActivePort``), runs with a fresh
profile directory, and has networking features that call out (sync, component updates) turned off.

Example::

    with HeadlessChromium() as browser:
        browser.navigate("http://127.0.0.1:8765/")
        browser.wait_for("window.teleskillConsole && window.teleskillConsole.points > 10")
        browser.screenshot("console.png")
"""

from __future__ import annotations

import base64
import itertools
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from teleskill.errors import TeleskillError

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-dev-shm-usage",
    "--mute-audio",
    "--autoplay-policy=no-user-gesture-required",
)


def find_chromium() -> str:
    """Path of the Chromium executable; TeleskillError saying how to install it when there is none."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise TeleskillError("no Chromium found: install Debian's package (`apt-get install -y chromium` or `make browser-deps`)")


class HeadlessChromium:
    """One headless Chromium process with one page, driven over DevTools.

    Args:
        executable: browser path (default: :func:`find_chromium`).
        width, height: viewport size [CSS px].
        start_timeout_s: how long to wait for the DevTools endpoint [s].
    """

    def __init__(self, executable: str | None = None, width: int = 1280, height: int = 900,
                 start_timeout_s: float = 20.0) -> None:
        import websocket  # websocket-client (dev extra)

        self._profile = Path(tempfile.mkdtemp(prefix="teleskill-chromium-"))
        args = [executable or find_chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}",
                "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
                f"--window-size={width},{height}", "about:blank"]
        self._log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty browser can never block on it
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=self._log)
        self._ids = itertools.count(1)
        self.events: list[dict] = []
        port_file = self._profile / "DevToolsActivePort"
        deadline = time.monotonic() + start_timeout_s
        while not (port_file.exists() and len(port_file.read_text().splitlines()) >= 2):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self._log.seek(0)
                err = self._log.read().decode(errors="replace")[-2000:]
                self.close()
                raise TeleskillError(f"Chromium did not open its DevTools port within {start_timeout_s} s. {err}")
            time.sleep(0.05)
        port, path = port_file.read_text().splitlines()[:2]
        self._ws = websocket.create_connection(f"ws://127.0.0.1:{port}{path}", timeout=30, suppress_origin=True)
        target = self.send("Target.createTarget", {"url": "about:blank"}, session=False)["targetId"]
        self._session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True},
                                  session=False)["sessionId"]
        self.send("Page.enable")
        self.send("Runtime.enable")
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})

    def send(self, method: str, params: dict | None = None, session: bool = True) -> dict:
        """Call a DevTools method and return its ``result`` (events that arrive meanwhile go to :attr:`events`)."""
        msg_id = next(self._ids)
        msg: dict[str, Any] = {"id": msg_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = self._session
        self._ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self._ws.recv())
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise TeleskillError(f"DevTools {method} failed: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def navigate(self, url: str, timeout_s: float = 15.0) -> None:
        """Open ``url`` and wait until the document has loaded."""
        self.send("Page.navigate", {"url": url})
        self.wait_for("document.readyState === 'complete'", timeout_s)

    def evaluate(self, expression: str) -> Any:
        """Evaluate JavaScript in the page and return its JSON value (promises are awaited)."""
        res = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in res:
            raise TeleskillError(f"page script failed: {res['exceptionDetails'].get('text')} in {expression!r}")
        return res["result"].get("value")

    def wait_for(self, expression: str, timeout_s: float = 10.0, poll_s: float = 0.05) -> Any:
        """Poll ``expression`` until it is truthy; return its value. TeleskillError on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise TeleskillError(f"timed out after {timeout_s} s waiting for {expression!r} (last: {value!r})")
            time.sleep(poll_s)

    def screenshot(self, path: str | Path) -> Path:
        """Save a PNG of the viewport to ``path`` and return it."""
        data = self.send("Page.captureScreenshot", {"format": "png"})["data"]
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(base64.b64decode(data))
        return out

    def console_errors(self) -> list[str]:
        """Uncaught page exceptions seen so far (from ``Runtime.exceptionThrown`` events)."""
        return [e["params"]["exceptionDetails"].get("text", "") for e in self.events
                if e.get("method") == "Runtime.exceptionThrown"]

    def close(self) -> None:
        """Close the browser and delete its profile (idempotent)."""
        ws = getattr(self, "_ws", None)
        if ws is not None:
            try:
                ws.send(json.dumps({"id": next(self._ids), "method": "Browser.close"}))
            except Exception:  # the browser may already be gone
                pass
            ws.close()
            self._ws = None
        if self._proc.poll() is None:
            try:
                self._proc.wait(3)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(3)
        self._log.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> HeadlessChromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

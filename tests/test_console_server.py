import io
import json
import socket

import httpx
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from teleskill.cli import app
from teleskill.console.hub import ConsoleHub
from teleskill.console.server import generate_token, is_loopback, serve_console
from teleskill.errors import ConfigError

POST_HEADERS = {"X-Teleskill-Console": "1"}


@pytest.fixture
def served():
    hub = ConsoleHub()
    server = serve_console(hub, port=0)
    yield hub, server
    server.stop()


def test_page_static_and_state(served):
    hub, server = served
    hub.publish_tick(1.5, xi_hat=0.3, speed_factor=0.77, mode="downward", gripper=0.2, controller="operator", episode=4, round_index=1, task="pick_and_place")
    page = httpx.get(server.url)
    assert page.status_code == 200 and "PAUSE ROBOT" in page.text
    for name in ("console.js", "console.css", "plot.js"):
        assert httpx.get(server.url + f"static/{name}").status_code == 200
    snap = httpx.get(server.url + "api/state").json()
    assert snap["paused"] is False
    assert snap["ticks"][-1]["controller"] == "operator" and snap["ticks"][-1]["episode"] == 4


def test_frame_is_jpeg_of_latest_image(served):
    hub, server = served
    assert httpx.get(server.url + "api/frame.jpg").status_code == 204
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :, 0] = 200
    hub.publish_frame(img, 0.1)
    r = httpx.get(server.url + "api/frame.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert r.headers["x-frame-seq"] == "1"
    decoded = np.asarray(Image.open(io.BytesIO(r.content)))
    assert decoded.shape == (48, 64, 3)
    assert abs(int(decoded[..., 0].mean()) - 200) < 8 and decoded[..., 1].mean() < 10


def test_pause_and_resume_are_posts_with_csrf_header_and_recorded(served):
    hub, server = served
    assert httpx.post(server.url + "api/pause").status_code == 403  # no console header: refused
    assert not hub.paused
    r = httpx.post(server.url + "api/pause", headers=POST_HEADERS)
    assert r.status_code == 200 and r.json() == {"paused": True} and hub.paused
    assert httpx.get(server.url + "api/pause").status_code == 405
    r = httpx.post(server.url + "api/resume", headers=POST_HEADERS)
    assert r.json() == {"paused": False} and not hub.paused
    kinds = [(e["kind"], e["detail"]["source"]) for e in httpx.get(server.url + "api/events").json()]
    assert kinds == [("pause", "console"), ("resume", "console")]


def test_loopback_server_rejects_foreign_host_header(served):
    _, server = served
    assert httpx.get(server.url, headers={"Host": "attacker.example:8765"}).status_code == 421
    assert httpx.get(server.url, headers={"Host": f"localhost:{server.port}"}).status_code == 200


def test_event_stream_sends_snapshot_then_live_messages(served):
    hub, server = served
    hub.publish_event("episode_start", 0.0, {"episode": 0})
    seen = []
    with httpx.stream("GET", server.url + "api/stream", timeout=10) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        channel = None
        for line in r.iter_lines():
            if line.startswith("event: "):
                channel = line[7:]
            elif line.startswith("data: "):
                seen.append((channel, json.loads(line[6:])))
                if channel == "hello":
                    hub.publish_tick(0.5, xi_hat=0.9, speed_factor=0.53, mode="forward", gripper=1.0, controller="robot", episode=0, round_index=0, task="pouring")
                    hub.publish_event("help_request", 0.5, {"xi_hat": 0.9})
                if len(seen) == 3:
                    break
    assert seen[0][0] == "hello" and seen[0][1]["events"][0]["kind"] == "episode_start"
    assert seen[1] == ("tick", hub.ticks()[-1])
    assert seen[2][0] == "event" and seen[2][1]["kind"] == "help_request"


def test_non_loopback_bind_needs_allow_remote_and_token():
    hub = ConsoleHub()
    with pytest.raises(ConfigError, match="allow-remote"):
        serve_console(hub, host="0.0.0.0", port=0)
    with pytest.raises(ConfigError, match="token"):
        serve_console(hub, host="0.0.0.0", port=0, allow_remote=True)
    token = generate_token()
    server = serve_console(hub, host="0.0.0.0", port=0, allow_remote=True, token=token)
    try:
        base = f"http://127.0.0.1:{server.port}/"
        assert httpx.get(base).status_code == 401
        assert httpx.get(base + "api/state", params={"token": "wrong"}).status_code == 401
        page = httpx.get(base, params={"token": token})
        assert page.status_code == 200 and token in page.text  # the page carries the token
        assert httpx.get(base + "api/state", headers={"X-Teleskill-Token": token}).status_code == 200
        no_token = httpx.post(base + "api/pause", headers=POST_HEADERS)
        assert no_token.status_code == 401 and not hub.paused
        ok = httpx.post(base + "api/pause", headers={**POST_HEADERS, "X-Teleskill-Token": token})
        assert ok.status_code == 200 and hub.paused
        assert server.url == f"http://{socket.gethostname()}:{server.port}/?token={token}"
    finally:
        server.stop()
    assert not server.running


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1") and is_loopback("127.0.0.2")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.10") and not is_loopback("robot-pc")


def test_port_in_use_is_a_clear_error(served):
    _, server = served
    with pytest.raises(ConfigError, match="another --port"):
        serve_console(ConsoleHub(), port=server.port)


def test_cli_refuses_remote_bind_and_needs_demo():
    runner = CliRunner()
    r = runner.invoke(app, ["console", "--demo", "--host", "0.0.0.0", "--port", "0"])
    assert r.exit_code == 2 and "allow-remote" in r.output
    r = runner.invoke(app, ["console"])
    assert r.exit_code == 2 and "--demo" in r.output


def test_cli_demo_runs_and_stops():
    r = CliRunner().invoke(app, ["console", "--demo", "--stand-in", "--port", "0", "--duration", "1"])
    assert r.exit_code == 0, r.output
    assert "console: http://127.0.0.1:" in r.output and "StandInWorkcell" in r.output
    ticks = int(r.output.split("stopped after ")[1].split()[0])
    assert 15 <= ticks <= 45  # realtime at 30 Hz for about 1 s


def test_static_path_with_a_nul_byte_is_a_404_not_a_500(served):
    """Issue 19 item 8: ``/static/%00`` made ``os.stat`` raise ValueError (500 and a traceback)."""
    _, server = served
    base = server.url.split("?")[0]
    query = server.url[len(base):]
    for bad in ("static/%00", "static/console.js%00", "static/%00/x"):
        res = httpx.get(base + bad + query)
        assert res.status_code == 404, (bad, res.status_code)
    assert httpx.get(base + "static/console.js" + query).status_code == 200

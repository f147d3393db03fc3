import threading
import time

import numpy as np
import pytest

from teleskill.console.hub import ConsoleHub, Subscription


def _tick(hub, t, xi=0.2):
    hub.publish_tick(t, xi_hat=xi, speed_factor=1.0 / (1.0 + xi), mode="forward", gripper=1.0, controller="robot", episode=0, round_index=0, task="pouring")


def test_ticks_and_events_reach_subscribers_in_order():
    hub = ConsoleHub()
    sub = hub.subscribe()
    _tick(hub, 0.1)
    hub.publish_event("help_request", 0.1, {"xi_hat": np.float32(0.7)})
    _tick(hub, 0.2)
    msgs = sub.drain()
    assert [m[0] for m in msgs] == ["tick", "event", "tick"]
    assert msgs[0][1]["t"] == pytest.approx(0.1)
    assert msgs[1][1]["kind"] == "help_request"
    assert isinstance(msgs[1][1]["detail"]["xi_hat"], float)  # numpy scalar made JSON-friendly
    assert [e["kind"] for e in hub.events()] == ["help_request"]
    assert len(hub.ticks()) == 2


def test_non_finite_values_become_none():
    hub = ConsoleHub()
    hub.publish_tick(1.0, xi_hat=float("nan"), speed_factor=float("inf"), mode="forward", gripper=0.5, controller="robot", episode=1, round_index=2, task="pouring")
    tick = hub.ticks()[-1]
    assert tick["xi_hat"] is None and tick["speed_factor"] is None
    assert tick["gripper"] == 0.5 and tick["episode"] == 1 and tick["round"] == 2
    hub.publish_event("episode_end", 2.0, {"success": False, "score": float("nan")})
    assert hub.events()[-1]["detail"] == {"success": False, "score": None}


def test_full_subscription_drops_oldest_and_never_blocks_publisher():
    hub = ConsoleHub(subscriber_queue=8)
    sub = hub.subscribe()  # nobody reads it
    t0 = time.perf_counter()
    for k in range(2000):
        _tick(hub, k * 0.033)
    elapsed = time.perf_counter() - t0
    assert sub.qsize() == 8
    assert sub.dropped == 2000 - 8
    assert [m[1]["t"] for m in sub.drain()][0] == pytest.approx(1992 * 0.033)
    assert elapsed < 1.0  # 2000 publishes, not blocked by the full buffer


def test_pause_resume_flag_and_events():
    hub = ConsoleHub()
    _tick(hub, 3.0)
    assert not hub.paused
    hub.request_pause()
    assert hub.paused
    hub.request_resume(source="keyboard")
    assert not hub.paused
    ev = hub.events()
    assert [(e["kind"], e["detail"]["source"], e["t"]) for e in ev] == [("pause", "console", 3.0), ("resume", "keyboard", 3.0)]
    assert ev[0]["seq"] < ev[1]["seq"]


def test_frames_keep_latest_copy_and_reject_bad_ones():
    hub = ConsoleHub()
    assert hub.latest_frame() is None
    img = np.zeros((4, 5, 3), np.uint8)
    hub.publish_frame(img, 0.5)
    img[:] = 255  # the publisher reuses its buffer: the hub must have copied
    f = hub.latest_frame()
    assert f.seq == 1 and f.t == 0.5 and f.image.shape == (4, 5, 3) and f.image.max() == 0
    hub.publish_frame(np.zeros((4, 5), np.uint8), 0.6)
    hub.publish_frame(np.zeros((4, 5, 3), np.float32), 0.7)
    assert hub.rejected_frames == 2 and hub.latest_frame().seq == 1
    hub.publish_frame(np.ones((2, 2, 3), np.uint8), 0.8)
    assert hub.latest_frame().seq == 2


def test_event_kind_must_be_named():
    with pytest.raises(ValueError, match="non-empty"):
        ConsoleHub().publish_event("", 0.0)


def test_subscription_get_waits_and_close_wakes():
    sub = Subscription(4)
    assert sub.get(timeout=0.01) is None
    threading.Timer(0.05, sub.put, args=("event", {"k": 1})).start()
    assert sub.get(timeout=2.0) == ("event", {"k": 1})
    threading.Timer(0.05, sub.close).start()
    t0 = time.perf_counter()
    assert sub.get(timeout=5.0) is None
    assert time.perf_counter() - t0 < 2.0
    sub.put("tick", {})
    assert sub.qsize() == 0  # closed: no more messages


def test_concurrent_publishers_lose_nothing_and_keep_sequence():
    hub = ConsoleHub(subscriber_queue=10_000)
    sub = hub.subscribe()

    def work(k):
        for i in range(200):
            hub.publish_event("takeover" if k % 2 else "handback", i * 0.01, {"thread": k})

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    ev = hub.events()
    assert len(ev) == 800
    assert [e["seq"] for e in ev] == list(range(1, 801))
    assert [m[1]["seq"] for m in sub.drain()] == list(range(1, 801))
    hub.unsubscribe(sub)
    assert hub.subscriber_count == 0

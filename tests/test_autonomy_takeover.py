"""OperatorTakeover: trigger held = operator in control, lost stream = hold, menu ends, help buzzes."""


from teleskill.autonomy.takeover import OperatorTakeover
from teleskill.devices.base import ControllerSample, Device


class ScriptDevice(Device):
    """Returns the sample a test put in ``self.next`` (timestamp = loop time unless overridden)."""

    def __init__(self):
        self.next = {}
        self.pulses = []
        self.fail_haptic = False

    def connect(self):
        pass

    def read(self, now):
        kw = {"timestamp": now, **self.next}
        return ControllerSample(**kw)

    def haptic(self, strength, duration_s=0.05):
        if self.fail_haptic:
            raise OSError("controller asleep")
        self.pulses.append((strength, duration_s))


def test_trigger_takes_over_and_release_hands_back():
    dev = ScriptDevice()
    tk = OperatorTakeover(dev)
    assert not tk.update(0.0).takeover
    dev.next = {"trigger": 0.9}
    d = tk.update(0.1)
    assert d.takeover and d.reason == "trigger" and tk.in_control
    assert tk.update(0.2).takeover
    dev.next = {"trigger": 0.2}
    d = tk.update(0.3)
    assert not d.takeover and not tk.in_control
    assert [(e.kind, e.reason) for e in tk.events] == [("takeover", "trigger"), ("handback", "trigger_released")]


def test_lost_or_stale_stream_counts_as_operator_in_control():
    dev = ScriptDevice()
    tk = OperatorTakeover(dev)
    dev.next = {"tracking_valid": False}
    assert tk.update(1.0).reason == "device_lost" and tk.in_control
    dev.next = {"timestamp": 0.5}
    assert tk.update(1.0).takeover
    dev.next = {"trigger": float("nan")}
    assert tk.update(1.1).reason == "device_lost"
    dev.next = {}
    assert not tk.update(1.2).takeover


def test_help_request_buzzes_and_is_the_takeover_reason():
    dev = ScriptDevice()
    tk = OperatorTakeover(dev)
    tk.on_help_request(2.0)
    assert dev.pulses == [(1.0, 0.2)] and tk.events[-1].kind == "help_request"
    dev.next = {"trigger": 1.0}
    assert tk.update(2.4).reason == "help_request"
    dev.fail_haptic = True
    tk.on_help_request(3.0)  # a failing alert is logged, never raised
    assert tk.events[-1].kind == "haptic_failed"


def test_menu_press_ends_the_episode_and_reset_forgets():
    dev = ScriptDevice()
    tk = OperatorTakeover(dev)
    t = 0.0
    for pressed in [False] + [True] * 5 + [False] * 3:  # a button held at start is ignored
        dev.next = {"menu": pressed}
        tk.update(t)
        t += 1 / 30
    assert tk.episode_event == "save"
    tk.reset(0)
    assert tk.episode_event is None and tk.events == [] and not tk.in_control


"""Supervisor: a mistake-making driver fails alone; the supervisor predicts, takes over after its delay."""

from teleskill.operator.human_factors import HumanFactors
from teleskill.operator.mistake_study import run_supervised_episode
from teleskill.operator.supervisor import Supervisor
from teleskill.sim import make_workcell


def test_takeover_after_reaction_delay_on_missed_grasp():
    alone = run_supervised_episode("pick_place", 0, supervise=False, max_episode_s=12)
    assert alone.mistake == "poor_approach" and not alone.success
    helped = run_supervised_episode("pick_place", 0, supervise=True, max_episode_s=20)
    assert helped.takeovers, "the supervisor never took over"
    t, reason = helped.takeovers[0]
    assert reason == "grasp_missed"
    assert t > 2.0  # after the driver's own (missed) grasp, not at the start


def test_help_request_answered_after_delay_and_events_recorded():
    wc = make_workcell("pouring", seed=1)
    sup = Supervisor(wc, HumanFactors(reaction_delay_s=0.3), task="pouring", seed=1)
    sup.on_help_request(0.0)
    assert not sup.update(0.1).takeover
    d = sup.update(0.31)
    assert d.takeover and d.reason == "help_request"
    kinds = [e.kind for e in sup.events]
    assert kinds == ["help_request", "takeover"]
    sample = sup.device.read(0.35)
    assert sample.trigger == 1.0  # the supervisor's device now drives

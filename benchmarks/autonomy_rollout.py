"""Speed of the shared-autonomy loop on this CPU: rollout ticks per second and one tiny sap round.

1. ``rollout``: one pouring episode of ``--seconds`` simulated seconds with the demo-sized HSN
   (``teleskill.skills.config.demo_config()``: conv encoder 64x64, K = 64 MC-dropout passes), no
   supervisor, help requests off, 96x96 rear camera; figure = control ticks per wall-clock second
   (real time is 30 ticks/s) and the wall time per tick split into render / policy / rest.
2. ``rollout_supervised``: the same with the simulated supervisor (it takes over an untrained policy).
3. ``sap_round``: one Algorithm 2 round (1 rollout of 3 s, 20 fine-tuning steps, tiny model at 32x32)
   on a repository of two synthetic demonstrations, wall time [s].

Untrained weights (speed does not depend on training). Run:
``.venv/bin/python benchmarks/autonomy_rollout.py``; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from teleskill.autonomy.config import RolloutConfig, RunConfig, SapConfig
from teleskill.autonomy.rollout import Rollout
from teleskill.autonomy.sap import run_sap
from teleskill.data.repository import Repository
from teleskill.data.synthetic import synthetic_steps
from teleskill.inference.config import InferenceConfig
from teleskill.inference.policy import ConservativeSkillPolicy
from teleskill.operator.supervisor import Supervisor
from teleskill.sim import make_workcell
from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig, demo_config
from teleskill.skills.hsn import HSN
from teleskill.skills.synthetic import untrained_model


def model(cfg: HSNConfig) -> HSN:
    return untrained_model(cfg)


class Timed:
    """Accumulates wall time of a wrapped callable."""

    def __init__(self, fn):
        self.fn, self.s = fn, 0.0

    def __call__(self, *a, **k):
        t = time.perf_counter()
        try:
            return self.fn(*a, **k)
        finally:
            self.s += time.perf_counter() - t


def rollout(seconds: float, supervised: bool) -> dict:
    wc = make_workcell("pouring", seed=0)
    pol = ConservativeSkillPolicy(model(demo_config().model), InferenceConfig(help_enabled=False))
    sup = Supervisor(wc, task="pouring") if supervised else None
    ro = Rollout(wc, pol, supervisor=sup, config=RolloutConfig(max_duration_s=seconds))
    render, act = Timed(wc.render), Timed(pol.act)
    wc.render, pol.act = render, act
    t = time.perf_counter()
    res = ro.run(0)
    wall = time.perf_counter() - t
    wc.close()
    return {"ticks": res.steps, "wall_s": wall, "ticks_per_s": res.steps / wall,
            "render_ms_per_tick": 1e3 * render.s / res.steps, "policy_ms_per_tick": 1e3 * act.s / res.steps,
            "rest_ms_per_tick": 1e3 * (wall - render.s - act.s) / res.steps,
            "takeovers": res.takeovers, "correction_steps": res.correction_steps}


def sap_round() -> dict:
    tiny = HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                     decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        repo = Repository(root / "repo")
        for seed in range(2):
            w = repo.begin_episode("pouring", "teleop", seed=seed)
            for st in synthetic_steps(60, height=32, width=32, seed=seed, t0=1000.0 + 100 * seed):
                w.append(st)
            w.save(success=True)
        init = save_checkpoint(root / "init", model(tiny))
        cfg = SapConfig(run=RunConfig(display=False, rollout=RolloutConfig(max_duration_s=3.0, record_size=(32, 32)),
                                      inference=InferenceConfig(k=8, help_enabled=False, eps=0.002)),
                        rounds=1, rollouts=1, finetune_steps=20)
        cfg = replace(cfg, train=replace(cfg.train, batch_size=16))
        t = time.perf_counter()
        m = run_sap(cfg, init, repo, root / "out")[0]
        wall = time.perf_counter() - t
    return {"wall_s": wall, "rollout_wall_s": m.rollout_wall_s, "finetune_wall_s": m.finetune_wall_s,
            "train_items": m.train_items, "interventions": m.interventions_per_episode}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per rollout")
    args = ap.parse_args()
    torch.set_num_threads(2)
    out = {"rollout": rollout(args.seconds, False), "rollout_supervised": rollout(args.seconds, True),
           "sap_round": sap_round()}
    for k, v in out.items():
        print(k, {a: round(b, 3) if isinstance(b, float) else b for a, b in v.items()})
    print(json.dumps(out))


if __name__ == "__main__":
    main()

"""The experiment runner on the tiny config, end to end through the CLI, and its resumability."""

import json
import math

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from teleskill.cli import app
from teleskill.demo import DemoConfig
from teleskill.skills.checkpoint import save_checkpoint
from teleskill.skills.config import HSNConfig
from teleskill.skills.hsn import HSN

TINY = HSNConfig(horizon=4, nz=6, image_size=(32, 32), feature_dim=8, prior_hidden=32, prior_layers=2,
                 decoder_hidden=32, decoder_layers=2, encoder_rnn_hidden=16)


def tiny_checkpoint(path):
    torch.manual_seed(1)
    model = HSN(TINY)
    std = np.ones(9)
    std[:3] = 0.05
    model.normalizer.set_stats(np.zeros(16), np.ones(16), np.zeros(9), std)
    return str(save_checkpoint(path, model.eval()))


def one_round(policy, tuned):
    """A stand-in for one finished SAP round of ``policy`` that fine-tuned it into ``tuned``."""
    import math

    from teleskill.autonomy.sap import RoundMetrics

    return RoundMetrics(round=0, policy=str(policy), checkpoint=tuned, rollouts=1, successes=1, success_rate=1.0,
                        interventions_per_episode=0.0, human_action_ratio=0.0, correction_s=0.0, help_requests=0,
                        mean_response_delay_s=math.nan, safety_events=0, rohe=1.0, correction_episodes=0,
                        train_items=0, rollout_wall_s=0.0, finetune_wall_s=0.0)


def test_tiny_experiment_end_to_end_and_resume(tmp_path):
    ckpt = tiny_checkpoint(tmp_path / "ckpt")
    out = tmp_path / "exp"
    args = ["experiment", "paper", "--config", "configs/experiment_tiny.toml", "--out", str(out),
            "--set", f'policies.pick_place="{ckpt}"', "--only", "table2,csi,delay,uncertainty,sap,rotation"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    data = json.loads((out / "results.json").read_text())
    parts = data["parts"]
    assert set(parts) == {"table2", "csi", "delay", "uncertainty", "sap", "rotation"}
    assert data["config"]["table2"]["trials"] == 2 and data["software"]["teleskill"]
    assert [(c["task"], c["condition"], c["trials"]) for c in parts["table2"]["cells"]] == [
        ("pick_place", "static", 2), ("pick_place", "dynamic", 2)]
    assert {(p["delay_s"], p["csi"]) for p in parts["delay"]["points"]} == {(0.0, True), (0.0, False),
                                                                          (0.6, True), (0.6, False)}
    on = json.loads((out / "arms" / "csi_on" / "results.json").read_text())
    off = json.loads((out / "arms" / "csi_off" / "results.json").read_text())
    assert [t["seed"] for t in on["trials"]] == [t["seed"] for t in off["trials"]] == [0, 1]
    assert any(r["label"].startswith("dynamic") for r in parts["uncertainty"]["rows"])
    rows = parts["uncertainty"]["measures"]["table2_pick_place"]
    assert rows and all("failure_1s_after_0.5s" in r for r in rows)  # foresight beside "within 1 s"
    assert parts["rotation"]["modes"]["forward"]["max_violation_deg"] < 1e-6
    assert "unavailable" in parts["sap"]
    md = (out / "report.md").read_text()
    for fig in ("table2_success.png", "csi_speed_factor.png", "delay_sweep.png", "rotation_constraints.png"):
        assert (out / "figures" / fig).exists() and fig in md
    assert "paper (n=10)" in md and "9/30" in md
    # CSI's slow-down net of CSI off, from the two arms' own speed ratios (en dash where either is undefined)
    from teleskill.evaluation.report import _fmt
    from teleskill.evaluation.summary import net_slowdown

    r_on, r_off = (math.nan if a["summary"]["speed_ratio_high_low"] is None else a["summary"]["speed_ratio_high_low"]
                   for a in (on, off))
    assert "net of CSI off" in md and f"| {_fmt(net_slowdown(r_on, r_off), True)} |" in md
    # resumable: a second run skips every finished part and arm (nothing is re-run, results unchanged)
    stamp = (out / "arms" / "csi_on" / "results.json").stat().st_mtime_ns
    res2 = CliRunner().invoke(app, args)
    assert res2.exit_code == 0, res2.output
    assert (out / "arms" / "csi_on" / "results.json").stat().st_mtime_ns == stamp
    assert json.loads((out / "results.json").read_text())["parts"]["csi"] == parts["csi"]


def test_unknown_part_is_refused(tmp_path):
    res = CliRunner().invoke(app, ["experiment", "paper", "--config", "configs/experiment_tiny.toml",
                                   "--out", str(tmp_path), "--only", "table3"])
    assert res.exit_code == 1 and "unknown part" in res.output


def test_the_shipped_paper_config_trains_each_task_with_its_own_recipe(tmp_path, monkeypatch):
    """The shipped file names per-task cameras, demonstration counts, steps and model changes (the demo's), and
    every one of them reaches the training, collection and evaluation of that task only."""
    from teleskill.config import apply_overrides, load_config
    from teleskill.errors import ConfigError
    from teleskill.evaluation.experiments import PaperExperiment, PaperExperimentConfig
    from teleskill.skills.train import with_camera_views

    cfg = load_config(PaperExperimentConfig, "configs/experiment_paper.toml", [])
    pour, pick, multi = (cfg.train_for(t) for t in ("pouring", "pick_place", "multi_skill"))
    assert (pour.camera, pick.camera, multi.camera) == ("front", "wrist", "wrist+front")
    assert with_camera_views(multi).model.views == 2 and with_camera_views(pour).model.views == 1
    assert (pour.task, pick.task, multi.task) == ("pouring", "pick_place", "all")
    assert pour.model.prior_history == "prev_action" and pour.model.encoder_frozen
    assert pour.model.encoder_pretrain_steps > 0 and not pick.model.encoder_pretrain_steps
    assert pick.model.prior_history == "none" and not pick.model.encoder_frozen
    assert multi.model.prior_history == "prev_action" and multi.model.encoder_frozen  # pouring's recipe
    assert multi.model.mode_head and not pour.model.mode_head and not pick.model.mode_head
    assert pour.model.prior_heads == 4 and pick.model.prior_heads == 1
    # pouring's frozen encoder is the demo's narrower one, multi-skill takes it with pouring's recipe
    assert pour.model.conv_channels == multi.model.conv_channels == DemoConfig().model_for("pouring").conv_channels
    assert pick.model.conv_channels == cfg.train.model.conv_channels
    # only multi-skill's decoder sees the image (it lifted the pick-and-place sub-task, docs/results.md)
    assert multi.model.decoder_closed_loop and not pour.model.decoder_closed_loop and not pick.model.decoder_closed_loop
    # multi-skill's prior: 4 members per configuration mode; its encoder pretrained 3x longer (docs/results.md)
    assert multi.model.prior_by_mode and multi.model.prior_heads == 8 and not pour.model.prior_by_mode
    assert multi.model.encoder_pretrain_steps == 3 * pour.model.encoder_pretrain_steps == 9000
    assert cfg.calibrate.task_level["pouring"] < cfg.calibrate.level and "pick_place" not in cfg.calibrate.task_level
    assert pour.steps == multi.steps == 6000 and pick.steps == cfg.train.steps
    assert not multi.task_balance  # measured worse on held-out seeds (docs/results.md)
    assert cfg.collect.episodes_for("pick_place") == 200 and cfg.collect.episodes_for("multi_skill") == 70
    assert cfg.scene.recorded_cameras("pick_place") == ("wrist",)
    assert cfg.scene.recorded_cameras("pouring") == ("front",)
    assert cfg.scene.recorded_cameras("multi_skill") == ("wrist", "front")
    # the multi-skill policy trains on every scene task's episodes: with it in the run, they record its views too
    assert cfg.scene.recorded_cameras("pouring", ("pouring", "multi_skill")) == ("front", "wrist")
    assert cfg.scene.recorded_cameras("pick_place", ("multi_skill",)) == ("wrist", "front")
    assert cfg.scene.recorded_cameras("multi_skill", ("multi_skill",)) == ("wrist", "front")
    exp = PaperExperiment(cfg, tmp_path / "x", only=["table2"])
    assert set(exp.trained_tasks()) == {"pouring", "pick_place", "multi_skill"}
    exp = PaperExperiment(apply_overrides(cfg, ['table2.tasks=["pouring"]', "policies.pick_place=P"]), tmp_path / "y")
    assert exp.trained_tasks() == ("pouring",)  # the csi part's task; pick-and-place (delay, sap) is given
    seen = {}

    class _Report:
        def as_dict(self):
            return {}

    def fake_collect(root, cc, progress=True):
        seen[cc.task] = tuple(cc.cameras)
        return _Report()

    monkeypatch.setattr("teleskill.operator.collect.collect", fake_collect)
    full = PaperExperiment(cfg, tmp_path / "z", progress=False)
    for task in ("pouring", "pick_place", "multi_skill"):
        full._collect(task)
    assert seen == {"pouring": ("front", "wrist"), "pick_place": ("wrist", "front"), "multi_skill": ("wrist", "front")}
    # a second call that finds every episode recorded keeps the record of the collection that made them
    made = {"episodes": 40, "skipped_seeds": 0, "wall_s": 120.0}
    for rep in (made, {"episodes": 0, "skipped_seeds": 40, "wall_s": 0.1}):
        monkeypatch.setattr(_Report, "as_dict", lambda self, rep=rep: dict(rep))
        full._collect("pouring")
    assert full.results["pipeline"]["collect_pouring"]["episodes"] == 40
    assert full.results["pipeline"]["collect_pouring"]["rechecked"] == 1
    with pytest.raises(ConfigError, match="record_cameras"):
        apply_overrides(cfg, ['scene.record_cameras=["ceiling"]'])
    assert cfg.eval.seed >= 80000  # held out: no tuning range reaches it
    assert cfg.select.candidates == {"pouring": 2}
    assert cfg.sap.start_demonstrations == 50 < cfg.collect.episodes_for(cfg.sap.sap.run.task)
    assert cfg.inference_for("pouring").execute_steps == 5  # pouring re-plans halfway through each skill ...
    assert cfg.inference_for("pick_place").execute_steps == cfg.inference_for("multi_skill").execute_steps == 0
    sel = range(cfg.select.seed, cfg.select.seed + cfg.select.trials)  # selection seeds: apart from every other range
    assert not set(sel) & set(range(cfg.eval.seed, cfg.eval.seed + cfg.table2.trials))
    assert cfg.select.seed + cfg.select.trials <= cfg.collect.seed and cfg.select.seed > 70019
    for bad in ('task_model={pouring={prior_histroy="prev_action"}}', "collect.episodes_per_task={pourng=3}",
                "train_steps={pick=3}", "calibrate.task_level={pourng=0.1}", "calibrate.task_level={pouring=1.0}",
                "select.candidates={pourng=2}", "execute_steps={pourng=5}", "execute_steps={pouring=-1}",
                "execute_steps={pouring=11}"):
        with pytest.raises(ConfigError):
            load_config(PaperExperimentConfig, "configs/experiment_paper.toml", [bad])


def test_the_sap_part_measures_autonomous_success_before_the_first_round_and_after_the_last(tmp_path, monkeypatch):
    """The rounds themselves are replaced by a stand-in that 'fine-tunes' into another checkpoint; the part must
    evaluate the starting policy and that checkpoint on the same evaluation seeds and say whether success held."""

    import teleskill.autonomy.sap as sap

    ckpt, tuned = tiny_checkpoint(tmp_path / "ckpt"), tiny_checkpoint(tmp_path / "tuned")
    seen = []

    def rounds(cfg, policy, repo, out, **kw):
        seen.append(str(policy))
        return [one_round(policy, tuned)]

    monkeypatch.setattr(sap, "run_sap", rounds)
    out = tmp_path / "exp"
    (out / "data" / "repo").mkdir(parents=True)  # an (empty) repository: nothing to collect for the round copy
    res = CliRunner().invoke(app, ["experiment", "paper", "--config", "configs/experiment_tiny.toml", "--out", str(out),
                                   "--set", f'policies.pick_place="{ckpt}"', "--set", "sap.enabled=true",
                                   "--set", "sap.autonomy_trials=2", "--set", "sap.supervised_trials=2",
                                   "--set", "sap.sap.run.task=pick_place",
                                   "--set", "calibrate.enabled=false",
                                   "--only", "sap"])
    assert res.exit_code == 0, res.output
    auto = json.loads((out / "results.json").read_text())["parts"]["sap"]["autonomy"]
    assert seen == [ckpt]
    assert auto["before"]["trials"] == auto["after"]["trials"] == 2 and auto["seeds"] == [0, 1]
    assert auto["held"] == (auto["after"]["successes"] >= auto["before"]["successes"])
    before = json.loads((out / "arms" / "sap_before" / "results.json").read_text())
    after = json.loads((out / "arms" / "sap_after" / "results.json").read_text())
    assert before["config"]["policy"] == ckpt and after["config"]["policy"] == tuned
    assert [t["seed"] for t in before["trials"]] == [t["seed"] for t in after["trials"]] == [0, 1]
    # the human-action ratio of both policies, supervised, on the same scenes (the rounds draw new ones)
    part = json.loads((out / "results.json").read_text())["parts"]["sap"]
    sup = part["supervised"]
    for when, policy in (("before", ckpt), ("after", tuned)):
        arm = json.loads((out / "arms" / f"sap_supervised_{when}" / "results.json").read_text())
        assert arm["config"]["policy"] == policy and arm["config"]["supervisor"] is True
        assert [t["seed"] for t in arm["trials"]] == [0, 1]
        har = sum(t["correction_steps"] for t in arm["trials"]) / sum(t["steps"] for t in arm["trials"])
        assert sup[when]["human_action_ratio"] == pytest.approx(har) and sup[when]["trials"] == 2
    b, a = sup["before"]["human_action_ratio"], sup["after"]["human_action_ratio"]
    if b > 0:
        assert sup["relative_fall"] == pytest.approx(1 - a / b) and sup["fell_by_a_third"] == (1 - a / b >= 1 / 3)
    assert "same scenes" in (out / "report.md").read_text()


def test_candidate_selection_keeps_the_policy_that_succeeds_most_on_the_selection_seeds(tmp_path, monkeypatch):
    """Training and the selection rollouts are stand-ins; the runner must train candidate i with seed + i, run each
    on the selection seeds (static, CSI on), keep the best (the first on a tie) and not retrain on a resume."""
    from types import SimpleNamespace

    import teleskill.evaluation.experiments as ex
    import teleskill.skills.train as tr
    from teleskill.config import load_config

    trained, evaluated = [], []
    wins = {0: 3, 1: 7, 2: 7}  # candidate -> successes of 10

    def fake_train(cfg, repo, out_dir, progress=False, **kw):
        trained.append(cfg.seed)
        return SimpleNamespace(checkpoint=tiny_checkpoint(out_dir / "final"), steps=1, metrics={})

    def fake_eval(cfg, out_dir):
        i = int(out_dir.parent.name.split("_")[-1])
        evaluated.append((i, cfg.seed, cfg.trials, cfg.dynamic, cfg.csi, cfg.supervisor, cfg.inference.execute_steps))
        return SimpleNamespace(summary=SimpleNamespace(successes=wins[i], trials=cfg.trials))

    monkeypatch.setattr(tr, "train", fake_train)
    monkeypatch.setattr(ex, "evaluate", fake_eval)
    monkeypatch.setattr(ex.PaperExperiment, "_collect", lambda self, task: None)
    cfg = load_config(ex.PaperExperimentConfig, "configs/experiment_tiny.toml",
                      ["select.candidates={pouring=3}", "select.trials=10", "select.seed=90000",
                       "calibrate.enabled=false", "train.seed=5", "execute_steps={pouring=4}"])
    run = ex.PaperExperiment(cfg, tmp_path / "exp", progress=False)
    ckpt = run.policy("pouring")
    assert trained == [5, 6, 7]
    assert evaluated == [(i, 90000, 10, False, True, False, 4) for i in range(3)]  # pouring's own re-planning
    assert "candidate_1" in ckpt  # 7 of 10, before candidate 2's tie
    rows = run.results["pipeline"]["select_pouring"]
    assert [(r["candidate"], r["seed"], r["successes"]) for r in rows] == [(0, 5, 3), (1, 6, 7), (2, 7, 7)]
    assert run.results["pipeline"]["train_pouring"]["selected_candidate"] == 1
    # resumed after candidate 1 (the checkpoint file gone): nothing trained twice, the same choice
    (tmp_path / "exp" / "policies" / "pouring" / "checkpoint.txt").unlink()
    trained.clear()
    again = ex.PaperExperiment(cfg, tmp_path / "exp", progress=False)
    again.results["pipeline"]["select_pouring"] = rows[:2]
    assert again.policy("pouring") == ckpt and trained == [7]


def test_sap_can_start_from_a_policy_of_the_first_demonstrations_only(tmp_path, monkeypatch):
    """sap.start_demonstrations = N: the round repository keeps the task's first N demonstrations (other tasks'
    episodes stay), the start policy trains on that copy once, and the rounds and both "before" arms run it."""

    import teleskill.autonomy.sap as sap
    import teleskill.evaluation.experiments as ex
    from teleskill.data.repository import Repository
    from teleskill.data.synthetic import synthetic_steps

    ckpt, start, tuned = (tiny_checkpoint(tmp_path / n) for n in ("ckpt", "start", "tuned"))
    out = tmp_path / "exp"
    with Repository(out / "data" / "repo") as repo:
        for i, task in enumerate(["pick_place", "pouring", "pick_place", "pick_place"]):
            w = repo.begin_episode(task, "scripted", seed=i)
            for st in synthetic_steps(12, height=32, width=32, seed=i, t0=1000.0 + 100 * i):
                w.append(st)
            w.save(success=True)
    seen, trained = [], []

    def rounds(cfg, policy, repo, out, **kw):
        seen.append(str(policy))
        return [one_round(policy, tuned)]

    def fake_train(self, task, tcfg, out_dir, key, repo_dir=None):
        with Repository(repo_dir) as r:
            trained.append((task, key, [(e.task, e.seed) for e in r.episodes()]))
        return start

    monkeypatch.setattr(sap, "run_sap", rounds)
    monkeypatch.setattr(ex.PaperExperiment, "_train_one", fake_train)
    args = ["experiment", "paper", "--config", "configs/experiment_tiny.toml", "--out", str(out),
            "--set", f'policies.pick_place="{ckpt}"', "--set", "sap.enabled=true", "--set", "sap.autonomy_trials=1",
            "--set", "sap.supervised_trials=1", "--set", "sap.sap.run.task=pick_place",
            "--set", "sap.start_demonstrations=2", "--set", "calibrate.enabled=false", "--only", "sap"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert trained == [("pick_place", "train_sap_start_pick_place",
                        [("pick_place", 0), ("pouring", 1), ("pick_place", 2)])]
    assert seen == [start]
    part = json.loads((out / "results.json").read_text())["parts"]["sap"]
    assert part["start_policy"] == {"checkpoint": start, "demonstrations": 2}
    assert "first 2 demonstrations" in (out / "report.md").read_text()
    for arm in ("sap_before", "sap_supervised_before"):
        assert json.loads((out / "arms" / arm / "results.json").read_text())["config"]["policy"] == start
    assert json.loads((out / "arms" / "sap_after" / "results.json").read_text())["config"]["policy"] == tuned
    with Repository(out / "data" / "repo") as r:  # the experiment's own repository is untouched
        assert len(r.episodes(task="pick_place")) == 3
    # a forced re-run of the part does not train the start policy again; too few demonstrations is a clear error
    res = CliRunner().invoke(app, [*args, "--force"])
    assert res.exit_code == 0, res.output
    assert len(trained) == 1 and seen == [start, start]
    res = CliRunner().invoke(app, [*args[:-2], "--set", "sap.start_demonstrations=3", "--only", "sap", "--force"])
    assert res.exit_code != 0 and "start_demonstrations = 2" in res.output and "Traceback" not in res.output
    with pytest.raises(Exception, match="start_demonstrations = 5"):
        ex._keep_first_demonstrations(out / "data" / "repo", "pick_place", 5)

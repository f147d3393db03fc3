"""eval end to end on a tiny untrained policy: results.json fields, report figures, seeds, CSI arms."""

import json
from dataclasses import fields, replace

import numpy as np
import pytest

from teleskill.evaluation.harness import EvalConfig, evaluate, run_trials
from teleskill.evaluation.report import write_report
from teleskill.evaluation.results import ArmSummary, EvalResult, TrialResult
from teleskill.inference.config import InferenceConfig
from tiny_policy import save_tiny_checkpoint


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return save_tiny_checkpoint(tmp_path_factory.mktemp("ckpt"))


def config(ckpt, **kw):
    base = EvalConfig(policy=ckpt, task="pick_place", trials=4, workers=2, max_duration_s=0.6, inference=InferenceConfig(k=8),
                      record_size=(32, 32), supervisor=True, video_size=(64, 96), progress=False)
    return replace(base, **kw)


@pytest.fixture(scope="module")
def evaluated(ckpt, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    res = evaluate(config(ckpt, videos=["first_failure", "first_success"]), out)
    return res, out


def test_results_json_has_every_field(evaluated):
    res, out = evaluated
    data = json.loads((out / "results.json").read_text())
    assert set(data) >= {"config", "software", "trials", "summary", "wall_s", "trials_per_minute", "videos"}
    assert len(data["trials"]) == 4
    for t in data["trials"]:
        assert set(t) == {f.name for f in fields(TrialResult)}
        assert len(t["xi_hat"]) == t["steps"] == len(t["tick_time"]) == len(t["actor"])
        assert len(t["tcp_speed"]) == t["steps"] - 1
    assert set(data["summary"]) == {f.name for f in fields(ArmSummary)}
    assert data["software"]["teleskill"] and data["config"]["task"] == "pick_place"
    assert [t["seed"] for t in data["trials"]] == [0, 1, 2, 3]
    again = EvalResult.from_dict(data)
    assert [t.outcome() for t in again.trials] == [t.outcome() for t in res.trials]


def test_video_of_first_failure_reproduces_the_trial(evaluated):
    res, out = evaluated
    v = res.videos["first_failure"]
    assert v["reproduced"] is True
    assert v["frames"] == res.trials[v["index"]].steps
    assert (out / "videos").joinpath(v["path"].split("/")[-1]).stat().st_size > 1000
    assert "first_success" not in res.videos or res.videos["first_success"]["reproduced"]


def test_report_figures_exist(evaluated):
    res, out = evaluated
    md, html = write_report(res.to_dict(), out)
    text = md.read_text()
    for name in ("eval_success.png", "eval_speed_factor.png", "xi_pick_place.png"):
        assert (out / "figures" / name).stat().st_size > 2000
        assert name in text
    page = html.read_text()
    assert page.count("data:image/png;base64,") == 3 and "src='figures/" not in page


def test_same_seeds_same_outcomes_in_process(ckpt, evaluated):
    res, _ = evaluated
    # one worker, in this process: the same seeds give the same outcomes as the two spawned workers
    again = run_trials(config(ckpt, workers=1), indices=[0, 1])
    assert [t.outcome() for t in again] == [t.outcome() for t in res.trials[:2]]
    assert again[0].xi_hat[:5] == pytest.approx(res.trials[0].xi_hat[:5])


def test_csi_arms_share_seeds_and_csi_off_has_no_caution(ckpt):
    on = run_trials(config(ckpt, workers=1, trials=2, supervisor=False, max_duration_s=0.4))
    off = run_trials(config(ckpt, workers=1, trials=2, supervisor=False, max_duration_s=0.4, csi=False))
    assert [t.seed for t in on] == [t.seed for t in off] == [0, 1]
    sf_on = np.array(on[0].speed_factor)
    # CSI off acts without caution, but still measures the MC-dropout uncertainty (logged, not acted on)
    assert np.all(np.array(off[0].speed_factor) == 1.0) and np.all(np.array(off[0].xi) > 0.0)
    assert off[0].decisions and all(d["det_std"] > 0.0 for d in off[0].decisions)
    assert np.all(sf_on <= 1.0) and np.any(sf_on < 1.0) and np.all(np.array(on[0].xi) > 0.0)


def test_csi_off_executes_the_dropout_free_prior(ckpt):
    """The CSI-off arm's skill is the prior's without dropout, whatever the MC-dropout passes beside it draw."""
    from teleskill.evaluation.policies import build_policy

    image, state = np.zeros((32, 32, 3), np.uint8), np.zeros(16)
    steps = [build_policy(ckpt, csi=False, help_requests=True, inference=InferenceConfig(k=8, seed=s)).act(image, state)
             for s in (0, 1)]
    on = build_policy(ckpt, csi=True, help_requests=False, inference=InferenceConfig(k=8, seed=0)).act(image, state)
    np.testing.assert_array_equal(steps[0].z, steps[1].z)  # the dropout draws do not reach the executed skill
    assert steps[0].xi != steps[1].xi and min(s.xi for s in steps) > 0.0  # ... only the logged uncertainty
    assert all(s.speed_factor == 1.0 for s in steps) and not np.allclose(on.z, steps[0].z, atol=1e-6)
    policy = build_policy(ckpt, csi=False, help_requests=True)
    assert policy.cfg.z_source == "deterministic" and not policy.cfg.help_enabled


def test_eval_cli_writes_results_and_report(ckpt, tmp_path):
    from typer.testing import CliRunner

    from teleskill.cli import app

    res = CliRunner().invoke(app, ["eval", "--policy", ckpt, "--task", "pick_place", "--trials", "2", "--workers", "1",
                                   "--csi", "off", "--out", str(tmp_path), "--set", "max_duration_s=0.3",
                                   "--set", "inference.k=4", "--set", "record_size=[32, 32]"])
    assert res.exit_code == 0, res.output
    last = json.loads(res.output.strip().splitlines()[-1])
    assert last["trials"] == 2 and last["csi"] is False and last["success_ci95"][1] > 0
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["config"]["csi"] is False and data["config"]["inference"]["k"] == 4
    assert (tmp_path / "report.html").exists() and (tmp_path / "figures" / "eval_success.png").exists()
    bad = CliRunner().invoke(app, ["eval", "--policy", str(tmp_path / "nope"), "--out", str(tmp_path)])
    assert bad.exit_code == 1 and "does not exist" in bad.output


def test_nested_csi_off_is_refused_not_silently_overridden():
    from teleskill.config import apply_overrides
    from teleskill.errors import ConfigError

    with pytest.raises(ConfigError, match="--csi off"):
        apply_overrides(EvalConfig(policy="p"), ["inference.csi=false"])
    off = apply_overrides(EvalConfig(policy="p"), ["csi=false"])
    assert off.csi is False

"""View sets ("wrist+front"): composing frames, the shared-weight multi-view encoder, training and rollouts on them."""

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from teleskill.autonomy.config import RolloutConfig
from teleskill.autonomy.rollout import Rollout
from teleskill.cameras.views import compose_views, render_views, view_frames, view_names
from teleskill.data import Repository
from teleskill.data.dataset import SkillDataset
from teleskill.data.synthetic import synthetic_steps
from teleskill.errors import ConfigError, DataError
from teleskill.inference.config import InferenceConfig
from teleskill.inference.policy import ConservativeSkillPolicy
from teleskill.skills.checkpoint import load_checkpoint
from teleskill.skills.config import HSNConfig, TrainConfig
from teleskill.skills.hsn import HSN
from teleskill.skills.train import with_camera_views


def _frames(value, shape=(5, 8, 6, 3)):
    return np.full(shape, value, np.uint8)


def test_view_names():
    assert view_names("rear") == ("rear",)
    assert view_names("wrist+front") == ("wrist", "front")
    for bad in ("wrist+", "+front", "front+front"):
        with pytest.raises(ValueError):
            view_names(bad)


def test_compose_views_places_views_left_to_right_at_one_size():
    a, b = _frames(10), _frames(200, (5, 16, 12, 3))
    out = compose_views([a, b])
    assert out.shape == (5, 8, 12, 3)
    assert (out[:, :, :6] == 10).all() and (out[:, :, 6:] == 200).all()
    single = compose_views([a[0], b[0]], size=(4, 4))
    assert single.shape == (4, 8, 3)
    with pytest.raises(ValueError, match="frame counts"):
        compose_views([a, a[:3]])


def test_view_frames_composes_resizes_and_names_what_is_missing():
    images = {"wrist": _frames(1), "front": _frames(2)}
    out = view_frames(images, "wrist+front", size=(8, 20))
    assert out.shape == (5, 8, 20, 3)
    assert (out[:, :, :10] == 1).all() and (out[:, :, 10:] == 2).all()
    whole = {"wrist+front": _frames(3, (5, 8, 12, 3))}  # a rollout records the view set whole
    assert view_frames(whole, "wrist+front", size=(4, 6)).shape == (5, 4, 6, 3)
    assert view_frames(images, "front") is images["front"]
    with pytest.raises(KeyError, match="rear"):
        view_frames(images, "rear+front")
    with pytest.raises(ValueError, match="split"):
        view_frames(images, "wrist+front", size=(8, 21))


def test_render_views_renders_each_view_at_the_asked_size():
    calls = []

    def render(name, h, w):
        calls.append((name, h, w))
        return np.full((h, w, 3), {"wrist": 5, "front": 9}[name], np.uint8)

    img = render_views(render, "wrist+front", 6, 4)
    assert img.shape == (6, 8, 3) and calls == [("wrist", 6, 4), ("front", 6, 4)]
    assert (img[:, :4] == 5).all() and (img[:, 4:] == 9).all()


def test_multi_view_encoder_encodes_each_view_with_the_same_weights():
    torch.manual_seed(0)
    model = HSN(HSNConfig(views=2, image_size=(32, 64), feature_dim=8)).eval()
    assert model.feature_dim == 16
    x = torch.randint(0, 255, (3, 3, 32, 64), dtype=torch.uint8)
    feat = model.encode_image(x)
    xn = (model.preprocess(x) - model.img_mean) / model.img_std
    single = model.image_encoder.encoder
    torch.testing.assert_close(feat[:, :8], single(xn[..., :32]))
    torch.testing.assert_close(feat[:, 8:], single(xn[..., 32:]))
    swapped = model.encode_image(torch.cat([x[..., 32:], x[..., :32]], dim=-1))
    torch.testing.assert_close(swapped, torch.cat([feat[:, 8:], feat[:, :8]], dim=1))  # which camera saw what
    with pytest.raises(ConfigError, match="split"):
        HSN(HSNConfig(views=2, image_size=(32, 63)))


def test_training_sets_the_views_from_the_camera_name():
    cfg = with_camera_views(TrainConfig(camera="wrist+front", model=HSNConfig(image_size=(64, 64))))
    assert cfg.model.views == 2 and tuple(cfg.model.image_size) == (64, 128)
    assert with_camera_views(cfg) == cfg  # already set: unchanged
    one = TrainConfig(camera="front")
    assert with_camera_views(one) == one
    with pytest.raises(ConfigError, match="views"):
        with_camera_views(TrainConfig(camera="front", model=HSNConfig(views=2, image_size=(64, 128))))


def _repo(tmp_path, cameras=("rear", "front")):
    repo = Repository(tmp_path / "repo")
    for seed in range(3):
        with repo.begin_episode("pouring", "teleop", seed=seed) as w:
            for s in synthetic_steps(16, height=24, width=24, cameras=cameras, seed=seed, t0=1000.0 + 100 * seed):
                w.append(s)
            w.save(True)
    return repo


def test_dataset_composes_a_view_set_and_refuses_a_camera_never_recorded(tmp_path):
    repo = _repo(tmp_path)
    ds = SkillDataset(repo, horizon=4, image_size=(24, 48), camera="rear+front")
    ep = repo.load(ds.rows[0].id)
    img = ds[2]["image"].numpy().transpose(1, 2, 0)
    assert img.shape == (24, 48, 3)
    np.testing.assert_array_equal(img[:, :24], ep.images["rear"][2])
    np.testing.assert_array_equal(img[:, 24:], ep.images["front"][2])
    with pytest.raises(DataError, match="no 'wrist' camera") as err:
        SkillDataset(repo, horizon=4, image_size=(24, 48), camera="wrist+front")
    assert "corrupt" not in str(err.value)


def test_cli_trains_a_two_view_policy_that_a_rollout_runs(tmp_path):
    from teleskill.cli import app
    from teleskill.sim import make_workcell

    _repo(tmp_path).close()
    sets = ["camera=\"rear+front\"", "model.image_size=[16, 16]", "model.horizon=4", "model.feature_dim=8",
            "model.prior_hidden=16", "model.decoder_hidden=16", "model.encoder_rnn_hidden=16", "steps=3",
            "batch_size=8", "threads=1", "device=\"cpu\""]
    args = ["train", "--repo", str(tmp_path / "repo"), "--out", str(tmp_path / "out"), "--task", "pouring", "--quiet"]
    r = CliRunner().invoke(app, [*args, *[x for s in sets for x in ("--set", s)]])
    assert r.exit_code == 0, r.output
    ckpt = json.loads(r.output.strip().splitlines()[-1])["checkpoint"]
    model, meta = load_checkpoint(ckpt)
    assert model.cfg.views == 2 and tuple(model.cfg.image_size) == (16, 32)

    wc = make_workcell("pouring", seed=0)
    try:
        policy = ConservativeSkillPolicy(model.eval(), InferenceConfig(k=4))
        ro = Rollout(wc, policy, config=RolloutConfig(camera="rear+front", max_duration_s=0.5, record_size=(16, 16)))
        img, rec = ro._images()
        assert img.shape == (16, 32, 3) and rec["rear+front"].shape == (16, 32, 3)
        np.testing.assert_array_equal(rec["rear+front"][:, :16], wc.render("rear", 16, 16))
        np.testing.assert_array_equal(rec["rear+front"][:, 16:], wc.render("front", 16, 16))
        res = ro.run(seed=0)
        assert res.robot_steps > 0 and not (res.failure or "").startswith("error")  # the policy drove the arm
        assert len(res.decisions) >= 1
    finally:
        wc.close()

"""The per-decision uncertainty measures, RND novelty and the conformal calibration (pure, fast)."""

import math

import numpy as np
import pytest
import torch

from teleskill.inference.calibrate import conformal_threshold, quantile_table
from teleskill.inference.measures import (
    chunk_shift,
    energy_distance,
    grip_spread,
    mean_spread,
    mixture_mi,
    prior_measures,
    quantile_normalise,
    rot_spread,
    running_score,
    tcp_spread,
)
from teleskill.inference.novelty import fit_rnd


def test_spread_and_mi_grow_with_disagreement_of_the_means():
    rng = np.random.default_rng(0)
    ls = np.full((64, 12), np.log(0.5))
    close = rng.normal(0, 0.01, (64, 12))
    far = rng.normal(0, 1.0, (64, 12))
    assert mean_spread(close, ls) < 1e-3 < 1.0 < mean_spread(far, ls)
    # tr Cov / tr E[sigma^2]: exact on a two-point set
    two = np.array([[1.0, 0.0], [-1.0, 0.0]])
    assert mean_spread(two, np.zeros((2, 2))) == pytest.approx(1.0 / 2.0)
    assert mixture_mi(np.zeros((8, 3)), np.zeros((8, 3))) == pytest.approx(0.0, abs=1e-12)
    assert mixture_mi(close, ls) < mixture_mi(far, ls)
    # one dimension, equal variances s^2, means +-1: 1/2 log(1 + 1/s^2)
    s2 = 0.25
    mu = np.array([[1.0], [-1.0]])
    assert mixture_mi(mu, np.full((2, 1), 0.5 * math.log(s2))) == pytest.approx(0.5 * math.log(1 + 1 / s2))


def test_prior_measures_det_std_is_the_papers():
    ls = np.random.default_rng(1).normal(-1, 0.1, (16, 4))
    m = prior_measures(np.zeros((16, 4)), ls)
    dets = np.exp(2 * ls.sum(1))
    assert m["det_std"] == pytest.approx(np.std(dets))
    assert m["logdet_std"] == pytest.approx(np.std(np.log(dets)))


def test_tcp_spread_in_metres_and_chunk_shift():
    k, h, dt = 32, 5, 0.1
    same = np.tile([0.1, 0.0, 0.0], (k, h, 1))
    assert tcp_spread(same, dt) == pytest.approx(0.0, abs=1e-12)
    spread = same.copy()
    spread[: k // 2, :, 1] = 0.2
    spread[k // 2 :, :, 1] = -0.2  # half the paths drift +y, half -y at 0.2 m/s
    expected = np.mean([0.2 * dt * (i + 1) for i in range(h)])
    assert tcp_spread(spread, dt) == pytest.approx(expected)
    assert chunk_shift(same, None, h) == 0.0
    assert chunk_shift(same, same, 2) == pytest.approx(0.0, abs=1e-12)
    moved = same + np.array([0.0, 0.0, 0.3])
    assert chunk_shift(moved, same, h) == pytest.approx(2 * 0.3)  # no overlap: last vs first step
    assert chunk_shift(moved, same, 3) > chunk_shift(same + 0.01, same, 3)
    assert energy_distance(np.zeros((4, 2)), np.ones((4, 2))) == pytest.approx(2 * math.sqrt(2))


def test_rot_spread_in_radians_and_grip_spread():
    from scipy.spatial.transform import Rotation

    k, h = 16, 4
    ident = np.tile([0.0, 0.0, 0.0, 1.0], (k, h, 1))
    assert rot_spread(ident) == pytest.approx(0.0, abs=1e-12)
    split = ident.copy()
    split[: k // 2] = Rotation.from_rotvec([0.0, 0.3, 0.0]).as_quat()
    split[k // 2 :] = Rotation.from_rotvec([0.0, -0.3, 0.0]).as_quat()  # half tip +0.3 rad about y, half -0.3
    assert rot_spread(split) == pytest.approx(0.3)
    assert rot_spread(2.0 * split) == pytest.approx(0.3)  # a non-unit quaternion is normalised
    bad = split.copy()
    bad[0, 0] = 0.0
    assert math.isnan(rot_spread(bad))
    with pytest.raises(ValueError, match="K, H, 4"):
        rot_spread(ident[..., :3])
    agree = np.ones((k, h))
    assert grip_spread(agree) == 0.0
    half = agree.copy()
    half[: k // 2] = -1.0  # half the samples open, half close: the largest disagreement
    assert grip_spread(half) == pytest.approx(1.0)
    assert grip_spread(3.0 * half[..., None]) == pytest.approx(1.0)  # clipped to [-1, 1]; (K, H, 1) accepted
    one_step = agree.copy()
    one_step[: k // 2, 0] = -1.0
    assert grip_spread(one_step) == pytest.approx(1.0 / h)


def test_running_score_and_quantile_normalise():
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    s = np.array([1.0, 3.0, np.nan, 5.0, 7.0])
    np.testing.assert_allclose(running_score(t, s, 1.0), [1.0, 2.0, 3.0, 5.0, 6.0])
    values, probs = [0.0, 1.0, 2.0], [0.0, 0.5, 1.0]
    assert quantile_normalise(0.5, values, probs, 0.5) == 0.0
    assert quantile_normalise(1.5, values, probs, 0.5) == pytest.approx(0.5)
    assert 0.999 < quantile_normalise(9.0, values, probs, 0.5) < 1.0
    assert quantile_normalise(math.nan, values, probs, 0.5) < 1.0


def test_conformal_threshold_bounds_false_alarms():
    rng = np.random.default_rng(0)
    cal = rng.normal(size=99)
    thr = conformal_threshold(cal, 0.05)
    assert thr == np.sort(cal)[94]  # ceil(100 * 0.95) = 95th smallest
    fresh = rng.normal(size=20000)
    assert (fresh > thr).mean() < 0.05 + 0.02
    with pytest.raises(ValueError, match="at least 19"):
        conformal_threshold(cal[:10], 0.05)
    v, p = quantile_table(np.r_[np.zeros(50), np.arange(50.0)])
    assert np.all(np.diff(v) > 0) and p[-1] == 1.0
    with pytest.raises(ValueError, match="distinct"):
        quantile_table(np.zeros(10))


def test_rnd_scores_novel_inputs_higher():
    torch.manual_seed(0)
    feat = torch.randn(512, 6) * 0.3
    st = torch.randn(512, 16) * 0.3
    from teleskill.inference.novelty import RNDConfig

    rnd, facts = fit_rnd(feat, st, RNDConfig(steps=200, hidden=32, embed_dim=8))
    assert facts["loss_last"] < facts["loss_first"]
    with torch.no_grad():
        seen = rnd.score(feat[:64], st[:64]).mean()
        novel = rnd.score(feat[:64] + 3.0, st[:64] - 3.0).mean()
    assert novel > 5 * seen


def test_inference_config_offers_every_measure():
    import typing

    from teleskill.inference.config import InferenceConfig
    from teleskill.inference.measures import MEASURES

    offered = typing.get_args(typing.get_type_hints(InferenceConfig)["measure"])
    assert set(offered) == {"auto", *MEASURES}

"""SkillDataset: shapes, padding and mask at episode ends, weights, filters, cache, split and stats."""

import numpy as np
import pytest
import torch

from teleskill.data import Repository
from teleskill.data.dataset import SkillDataset, action_stats, state_stats
from teleskill.data.split import split_episodes
from teleskill.data.synthetic import synthetic_steps
from teleskill.errors import DataError


def _repo(tmp_path, lengths=(14, 6), sources=("teleop", "correction")):
    repo = Repository(tmp_path / "repo")
    ids = []
    for n, src in zip(lengths, sources, strict=True):
        actor = "correction" if src == "correction" else "operator"
        with repo.begin_episode("pouring", src, round_index=0 if src == "teleop" else 1) as w:
            for s in synthetic_steps(n, cameras=("rear", "front"), actor=actor, seed=n):
                w.append(s)
            ids.append(w.save(True))
    return repo, ids


def test_items_shapes_padding_and_mask(tmp_path):
    repo, ids = _repo(tmp_path)
    ds = SkillDataset(repo, horizon=10, image_size=(32, 40), camera="front", correction_weight=3.0)
    assert len(ds) == 20
    item = ds[0]
    assert item["image"].dtype == torch.uint8 and item["image"].shape == (3, 32, 40)
    assert item["state"].dtype == torch.float32 and item["state"].shape == (16,)
    assert item["actions"].shape == (10, 9) and item["mask"].shape == (10,)
    assert item["mask"].sum() == 10 and item["weight"] == 1.0 and item["episode"] == ids[0] and item["t"] == 0
    ep = repo.load(ids[0])
    np.testing.assert_allclose(item["actions"].numpy(), ep.action[:10].astype(np.float32))
    last = ds[13]  # last step of the first episode: 1 real action, 9 padded
    assert last["t"] == 13 and last["mask"].tolist() == [1.0] + [0.0] * 9
    pad = last["actions"][1:].numpy()
    np.testing.assert_allclose(pad[:, :3], 0.0)
    np.testing.assert_allclose(pad[:, 3:7], np.tile([0, 0, 0, 1], (9, 1)))
    np.testing.assert_allclose(pad[:, 7], ep.action[-1, 7])
    np.testing.assert_allclose(pad[:, 8], 0.0)
    mid = ds[9]
    assert mid["mask"].sum() == 5
    corr = ds[14]
    assert corr["episode"] == ids[1] and corr["t"] == 0 and corr["weight"] == 3.0
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=8, shuffle=True)))
    assert batch["actions"].shape == (8, 10, 9)


def test_image_is_rgb_resized_frame(tmp_path):
    repo, ids = _repo(tmp_path)
    ds = SkillDataset(repo, image_size=(48, 64), camera="rear")  # recorded size: no resampling
    ep = repo.load(ids[0])
    np.testing.assert_array_equal(ds[3]["image"].numpy().transpose(1, 2, 0), ep.images["rear"][3])


def test_filters(tmp_path):
    repo, ids = _repo(tmp_path)
    assert len(SkillDataset(repo, sources=["correction"])) == 6
    assert len(SkillDataset(repo, rounds=[0])) == 14
    assert len(SkillDataset(repo, episode_ids=[ids[1]])) == 6
    with pytest.raises(DataError, match="no episodes"):
        SkillDataset(repo, task="pick_place")


def test_cache_hit_on_second_epoch(tmp_path):
    repo, _ = _repo(tmp_path)
    cache = tmp_path / "cache"
    first = SkillDataset(repo, image_size=(16, 16), cache_dir=cache)
    assert (first.cache_hits, first.cache_misses) == (0, 2)
    assert len(list(cache.glob("*.npz"))) == 2
    second = SkillDataset(repo, image_size=(16, 16), cache_dir=cache)
    assert (second.cache_hits, second.cache_misses) == (2, 0)
    for i in (0, 13, 19):
        for k in first[i]:
            assert torch.equal(first[i][k], second[i][k])
    other = SkillDataset(repo, image_size=(24, 24), cache_dir=cache)  # another size is another key
    assert other.cache_misses == 2


def test_split_and_stats(tmp_path):
    train, val = split_episodes(list(range(10)), 0.2, seed=1)
    assert len(val) == 2 and sorted(train + val) == list(range(10)) and not set(train) & set(val)
    assert split_episodes(list(range(10)), 0.2, seed=1) == (train, val)
    assert len(split_episodes([1, 2], 0.1)[1]) == 1
    repo, ids = _repo(tmp_path)
    ds = SkillDataset(repo)
    st = action_stats(ds)
    acts = np.concatenate([repo.load(i).action for i in ids])
    np.testing.assert_allclose(st.mean, acts.mean(0), atol=1e-6)
    np.testing.assert_allclose(st.std, acts.std(0), atol=1e-6)
    assert st.count == 20 and state_stats(ds).mean.shape == (16,)


def _flip_action_bytes(path):
    """Flip bytes inside the stored ``action`` array: same size, readable, different numbers."""
    import h5py

    with h5py.File(path, "r") as f:
        offset = f["action"].id.get_offset()
    assert offset is not None, "action must be stored contiguously for this test"
    with open(path, "r+b") as fh:
        fh.seek(offset + 8)
        good = fh.read(16)
        fh.seek(offset + 8)
        fh.write(bytes(b ^ 0x5A for b in good))
    return good


def test_corrupt_episode_is_refused_or_skipped_by_name_and_never_cached(tmp_path):
    """Issue 19 item 2: a same-size file with flipped bytes was trained on, and its frames stayed cached."""
    repo, ids = _repo(tmp_path)
    path = repo.path_of(ids[0])
    pristine = path.read_bytes()
    size = path.stat().st_size
    _flip_action_bytes(path)
    assert path.stat().st_size == size
    cache = tmp_path / "cache"
    with pytest.raises(DataError, match=rf"episode {ids[0]} .*checksum mismatch.*on_corrupt=skip"):
        SkillDataset(repo, image_size=(16, 16), cache_dir=cache)
    skipping = SkillDataset(repo, image_size=(16, 16), cache_dir=cache, on_corrupt="skip")
    assert [r.id for r in skipping.rows] == [ids[1]] and [i for i, _ in skipping.skipped] == [ids[0]]
    assert len(skipping) == 6
    path.write_bytes(pristine)  # the good file is back: training must see its frames, not cached corrupt ones
    restored = SkillDataset(repo, image_size=(16, 16), cache_dir=cache)
    fresh = SkillDataset(repo, image_size=(16, 16))
    assert len(restored) == len(fresh) == 20
    for i in range(len(fresh)):
        assert torch.equal(restored[i]["actions"], fresh[i]["actions"])


def test_cache_entry_from_an_unverified_build_is_rebuilt(tmp_path):
    """A cache entry without the verified checksum (written before verification) is not trusted."""
    repo, _ = _repo(tmp_path)
    cache = tmp_path / "cache"
    SkillDataset(repo, image_size=(16, 16), cache_dir=cache)
    for p in cache.glob("*.npz"):
        with np.load(p) as z:
            data = {k: z[k] for k in z.files if k != "verified_sha256"}
        np.savez(p, **data)
    again = SkillDataset(repo, image_size=(16, 16), cache_dir=cache)
    assert (again.cache_hits, again.cache_misses) == (0, 2)


def test_failed_episodes_without_corrections_are_left_out(tmp_path):
    """A failed scripted demonstration is no target; a failed rollout that holds a human correction is."""
    from dataclasses import replace as dc_replace

    repo = Repository(tmp_path / "repo")
    ids = {}
    for name, success, intervene in (("ok", True, False), ("failed", False, False), ("corrected", False, True)):
        with repo.begin_episode("pouring", "teleop") as w:
            for i, s in enumerate(synthetic_steps(8, cameras=("front",), seed=len(ids))):
                w.append(dc_replace(s, intervention=intervene and 2 <= i < 5))
            ids[name] = w.save(success)
    kept = {r.id for r in SkillDataset(repo, horizon=4, camera="front").rows}
    assert kept == {ids["ok"], ids["corrected"]}
    every = {r.id for r in SkillDataset(repo, horizon=4, camera="front", skip_failed=False).rows}
    assert every == set(ids.values())


def test_training_counts_max_episodes_after_leaving_failed_out(tmp_path):
    from teleskill.skills.config import HSNConfig, TrainConfig
    from teleskill.skills.hsn import HSN
    from teleskill.skills.train import _open_dataset

    repo = Repository(tmp_path / "repo")
    ids = []
    for success in (False, True, True):
        with repo.begin_episode("pouring", "teleop") as w:
            for s in synthetic_steps(8, cameras=("front",), seed=len(ids)):
                w.append(s)
            ids.append(w.save(success))
    repo.close()
    model = HSN(HSNConfig(horizon=4, nz=4, image_size=(16, 16), feature_dim=8, prior_hidden=16, prior_layers=1,
                          decoder_hidden=16, decoder_layers=1, encoder_rnn_hidden=8))
    ds = _open_dataset(tmp_path / "repo", TrainConfig(task="pouring", camera="front", max_episodes=2), model)
    assert [r.id for r in ds.rows] == ids[1:]
    with pytest.raises(DataError, match="skip_failed"):
        _open_dataset(tmp_path / "repo", TrainConfig(task="pouring", camera="front", max_episodes=1,
                                                     sources=["correction"]), model)


def test_task_balance_gives_every_task_the_same_total_weight(tmp_path):
    from teleskill.data.dataset import task_balance_factors

    f = task_balance_factors(["a", "a", "b"], np.array([10, 30, 20]))
    np.testing.assert_allclose(f, [60 / (2 * 40), 60 / (2 * 40), 60 / (2 * 20)])
    np.testing.assert_allclose(f[0] * 10 + f[1] * 30, f[2] * 20)  # each task's frames: N / G
    repo = Repository(tmp_path / "repo")
    for task, sub, n in (("pick_place", None, 12), ("pick_place", None, 12), ("multi_skill", "pouring", 8)):
        with repo.begin_episode(task, "teleop", metadata={"sub_task": sub} if sub else None) as w:
            for s in synthetic_steps(n, cameras=("rear",), seed=n):
                w.append(s)
            w.save(True)
    plain = SkillDataset(repo, horizon=4, image_size=(16, 16), camera="rear")
    bal = SkillDataset(repo, horizon=4, image_size=(16, 16), camera="rear", task_balance=True)
    assert {float(plain[i]["weight"]) for i in range(len(plain))} == {1.0}
    w = np.array([float(bal[i]["weight"]) for i in range(len(bal))])
    np.testing.assert_allclose(w[:24].sum(), w[24:].sum())  # 24 pick-and-place frames against 8 of pouring
    np.testing.assert_allclose(w[24:], 32 / (2 * 8))


def test_correction_items_and_oversampling(tmp_path):
    from teleskill.data.dataset import oversample_items

    repo, ids = _repo(tmp_path)  # 14 operator frames, then 6 correction frames
    ds = SkillDataset(repo, horizon=10, image_size=(32, 40), camera="front")
    flags = ds.correction_items()
    assert flags.dtype == bool and flags.tolist() == [False] * 14 + [True] * 6
    assert all(int(ds[i]["episode"]) == ids[1] for i in np.flatnonzero(flags))
    items = np.arange(len(ds))
    out = oversample_items(items, flags, 0.5)  # k = round(0.5 * 14 / (0.5 * 6)) = 2: each correction twice
    assert len(out) == 26 and np.bincount(out, minlength=20).tolist() == [1] * 14 + [2] * 6
    heavy = oversample_items(items, flags, 0.9)  # k = round(0.9 * 14 / (0.1 * 6)) = 21
    share = flags[heavy].mean()
    assert len(heavy) == 14 + 6 * 21 and 0.85 < share < 0.95
    np.testing.assert_array_equal(oversample_items(items, flags, 0.0), items)
    np.testing.assert_array_equal(oversample_items(items, flags, 0.1), items)  # below the natural 30 %: as is
    np.testing.assert_array_equal(oversample_items(items, np.zeros(20, bool), 0.5), items)  # nothing to repeat
    with pytest.raises(ValueError, match="share"):
        oversample_items(items, flags, 1.0)
    with pytest.raises(ValueError, match="shape"):
        oversample_items(items, flags[:3], 0.5)

"""LeRobot v3.0 and robomimic exports, aai4r import, mp4 round trip."""

import json

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from teleskill.data import Repository
from teleskill.data.export_lerobot import export_lerobot
from teleskill.data.export_robomimic import export_robomimic
from teleskill.data.import_aai4r import import_aai4r
from teleskill.data.synthetic import synthetic_image, synthetic_steps
from teleskill.data.video import count_frames, decode_mp4, write_mp4
from teleskill.errors import DataError


@pytest.fixture
def repo(tmp_path):
    repo = Repository(tmp_path / "repo")
    for n, success in ((9, True), (7, False)):
        with repo.begin_episode("pouring", "teleop") as w:
            for s in synthetic_steps(n, cameras=("rear", "front"), seed=n):
                w.append(s)
            w.save(success)
    return repo


def test_mp4_roundtrip(tmp_path):
    frames = [synthetic_image(i, 48, 64) for i in range(20)]
    assert write_mp4(tmp_path / "a.mp4", frames, 30.0) == 20
    decoded = list(decode_mp4(tmp_path / "a.mp4"))
    assert len(decoded) == 20 and decoded[0].shape == (48, 64, 3)
    assert np.abs(decoded[10].astype(int) - frames[10]).mean() < 10


def test_lerobot_v3_layout(repo, tmp_path):
    out = tmp_path / "lerobot"
    res = export_lerobot(repo, out)
    assert res.frames == 16 and res.episodes == 2 and res.fps == 30
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_frames"] == 16 and info["total_episodes"] == 2
    assert info["features"]["observation.state"]["shape"] == [16]
    assert info["features"]["observation.images.rear"]["dtype"] == "video"
    assert info["data_path"].format(chunk_index=0, file_index=0) == "data/chunk-000/file-000.parquet"
    data = pq.read_table(out / "data/chunk-000/file-000.parquet")
    for col in ("observation.state", "action", "timestamp", "frame_index", "episode_index", "index", "task_index",
                "next.done", "intervention"):
        assert col in data.column_names, col
    d = data.to_pydict()
    assert d["index"] == list(range(16)) and d["frame_index"][:9] == list(range(9)) and d["frame_index"][9] == 0
    assert d["next.done"][8] and d["next.done"][15] and sum(d["next.done"]) == 2
    ep0 = repo.load(repo.episodes()[0].id)
    np.testing.assert_allclose(np.array(d["action"][:9]), ep0.action, atol=1e-6)
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["length"] for e in eps] == [9, 7]
    assert eps[1]["dataset_from_index"] == 9 and eps[1]["dataset_to_index"] == 16
    assert eps[1]["videos/observation.images.front/from_timestamp"] == pytest.approx(9 / 30)
    assert eps[0]["tasks"] == ["pouring"] and "data/chunk_index" in eps[0]
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pydict()
    assert tasks == {"task_index": [0], "task": ["pouring"]}
    stats = json.loads((out / "meta/stats.json").read_text())
    assert len(stats["action"]["mean"]) == 9 and stats["action"]["count"] == [16]
    for cam in ("rear", "front"):
        assert count_frames(out / f"videos/observation.images.{cam}/chunk-000/file-000.mp4") == 16
    with pytest.raises(DataError, match="not empty"):
        export_lerobot(repo, out)


def test_robomimic_layout(repo, tmp_path):
    path = export_robomimic(repo, tmp_path / "rm", val_fraction=0.5)
    with h5py.File(path) as f:
        assert f["data"].attrs["total"] == 16
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "pouring"
        d0 = f["data/demo_0"]
        assert d0.attrs["num_samples"] == 9
        assert d0["actions"].shape == (9, 9) and d0["states"].shape == (9, 16)
        assert d0["dones"][-1] == 1 and d0["rewards"][-1] == 1.0 and f["data/demo_1/rewards"][-1] == 0.0
        assert d0["obs/rear_image"].shape == (9, 48, 64, 3) and d0["obs/rear_image"].dtype == np.uint8
        assert d0["obs/eef_pos"].shape == (9, 3)
        masks = sorted(list(f["mask/train"][()]) + list(f["mask/valid"][()]))
        assert masks == [b"demo_0", b"demo_1"]


def _aai4r_file(path, n=11, pad=3):
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 255, (n + pad, 480, 640, 3), dtype=np.uint8)
    states = rng.normal(size=(n + pad, 16))
    states[:, 14:16] = (1.0, 0.0)
    actions = rng.normal(size=(n + pad, 9))
    mask = np.r_[np.ones(n), np.zeros(pad)]
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        g = f.create_group("traj0")
        g["images"], g["states"], g["actions"], g["pad_mask"] = bgr, states, actions, mask
        g.create_group("info").create_dataset("operator_id", data=3)
        g.create_group("extra")
    return bgr[:n], states[:n], actions[:n]


def test_aai4r_import_roundtrip(tmp_path):
    src = tmp_path / "dataset" / "pouring" / "batch1" / "rollout_0.h5"
    bgr, states, actions = _aai4r_file(src)
    repo = Repository(tmp_path / "repo")
    rep = import_aai4r(repo, tmp_path / "dataset")
    assert len(rep.imported) == 1 and not rep.failed
    ep = repo.load(rep.imported[0])
    assert ep.info.task == "pouring" and ep.info.source == "teleop" and len(ep) == 11
    np.testing.assert_array_equal(ep.images["rear"], bgr[..., ::-1])
    np.testing.assert_allclose(ep.state, states)
    np.testing.assert_allclose(ep.action, actions)
    assert ep.done[-1] and not ep.done[:-1].any()
    assert ep.info.metadata["timestamps_synthesised"] is True and ep.info.metadata["info"]["operator_id"] == 3
    again = import_aai4r(repo, src, task="pouring")
    assert again.skipped == [str(src)] and len(repo.episodes()) == 1


def test_aai4r_bad_file_is_reported(tmp_path):
    bad = tmp_path / "pick_place" / "rollout_0.h5"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"not hdf5")
    rep = import_aai4r(Repository(tmp_path / "repo"), bad.parent)
    assert rep.failed and rep.failed[0][0] == str(bad) and not rep.imported

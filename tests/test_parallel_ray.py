"""The Ray backend on a local Ray runtime of 2 CPUs (one per test module): the same seeds give the same
trials and episodes as the local backend, a killed worker's episode is recorded exactly once, and a
checkpoint that exists only on the driver reaches the workers."""

import json
import os
import shutil
import signal
import sys
import tempfile
import threading
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="Ray is part of `make test` (pip install -e '.[dev,cluster]')")

from teleskill.data.repository import Repository  # noqa: E402
from teleskill.errors import ConfigError  # noqa: E402
from teleskill.evaluation.harness import EvalConfig, run_arm  # noqa: E402
from teleskill.inference.config import InferenceConfig  # noqa: E402
from teleskill.operator.collect import CollectConfig, collect  # noqa: E402
from teleskill.parallel import LocalBackend, WorkerSpec  # noqa: E402
from teleskill.parallel.ray_backend import RayBackend  # noqa: E402
from tiny_policy import save_tiny_checkpoint  # noqa: E402

# the fault-injection wrappers below travel to the Ray workers by value (tests/ is not on their path)
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])



@pytest.fixture(scope="module", autouse=True)
def ray_runtime():
    # Ray waits a fixed 30 s for its raylet; on this shared 2-core machine under heavy load (1-min load
    # average 30 seen) that once ran out, so the start is tried up to three times.
    for attempt in range(3):
        try:
            ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
            break
        except Exception:
            ray.shutdown()
            if attempt == 2:
                raise
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return save_tiny_checkpoint(tmp_path_factory.mktemp("ckpt"))


def eval_config(ckpt, **kw):
    base = EvalConfig(policy=ckpt, task="pick_place", trials=3, workers=2, max_duration_s=0.5, inference=InferenceConfig(k=8),
                      record_size=(32, 32), supervisor=True, progress=False)
    return replace(base, **kw)


def trial_record(t):
    """Every field of a trial but its wall time, as exact JSON (floats by repr; NaN equals NaN)."""
    d = asdict(t)
    d.pop("wall_s")
    return {k: json.dumps(v, sort_keys=True, default=str) for k, v in d.items()}


class DriverOnlyCheckpoint(RayBackend):
    """Deletes the driver's checkpoint right after packing it: the workers can only read the shipped copy."""

    def _shipped(self, spec):
        shipped = super()._shipped(spec)
        for path in spec.dirs.values():
            shutil.rmtree(path)
        return shipped


def test_eval_same_trials_on_ray_and_local_with_a_driver_only_checkpoint(ckpt, tmp_path):
    local = run_arm(eval_config(ckpt), backend=LocalBackend(1))  # in process: one start-up less
    only_here = shutil.copytree(ckpt, tmp_path / "driver_only")
    on_ray = run_arm(eval_config(str(only_here)), backend=DriverOnlyCheckpoint(2))
    assert not only_here.exists()
    assert on_ray.backend == "ray" and on_ray.retries == 0
    assert [t.index for t in on_ray.results] == [0, 1, 2]
    for a, b in zip(local.results, on_ray.results, strict=True):
        assert trial_record(a) == trial_record(b)


def test_shared_checkpoint_path_missing_on_the_worker_is_a_clear_error(ckpt, tmp_path):
    with pytest.raises(ConfigError, match="does not exist on worker node"):
        run_arm(eval_config(str(tmp_path / "nowhere"), trials=1), backend=RayBackend(1, dirs_via="shared"))


def episode_contents(root):
    """seed -> (arrays, metadata) of every scripted episode, wall-clock fields left out."""
    out = {}
    with Repository(root) as repo:
        assert repo.check().ok
        for row in repo.episodes():
            ep = repo.load(row.id)
            arrays = {"state": ep.state, "action": ep.action, "done": ep.done, "sim_time": ep.sim_time,
                      "actor": ep.actor, **{f"image_{k}": v for k, v in ep.images.items()}}
            meta = {k: v for k, v in row.metadata.items() if k not in ("cadence",)}
            assert row.seed not in out, f"seed {row.seed} recorded twice"
            out[row.seed] = (arrays, meta, row.success, row.length)
    return out


COLLECT = CollectConfig(task="pick_place", episodes=3, workers=2, seed=40, image_size=16, max_episode_s=1.0)


def test_collect_same_episodes_on_ray_and_local(tmp_path):
    rep_local = collect(tmp_path / "local", COLLECT, progress=False, backend=LocalBackend(1))
    rep_ray = collect(tmp_path / "ray", replace(COLLECT, backend="ray"), progress=False)
    assert [e.seed for e in rep_ray.episodes] == [e.seed for e in rep_local.episodes] == [40, 41, 42]
    assert [(e.success, e.steps, e.reason) for e in rep_ray.episodes] == \
        [(e.success, e.steps, e.reason) for e in rep_local.episodes]
    a, b = episode_contents(tmp_path / "local"), episode_contents(tmp_path / "ray")
    assert sorted(a) == sorted(b) == [40, 41, 42]
    for seed in a:
        (arr_a, meta_a, ok_a, n_a), (arr_b, meta_b, ok_b, n_b) = a[seed], b[seed]
        assert (meta_a, ok_a, n_a) == (meta_b, ok_b, n_b)
        assert arr_a.keys() == arr_b.keys() and "image_rear" in arr_a
        for k in arr_a:
            np.testing.assert_array_equal(arr_a[k], arr_b[k], err_msg=f"seed {seed} {k}")


class KillOnce:
    """Wraps a worker: on ``target`` (first time only, across processes) SIGKILLs its own process mid-run."""

    def __init__(self, inner, target, marker):
        self.inner, self.target, self.marker = inner, target, marker

    def run(self, item):
        if item == self.target and not os.path.exists(self.marker):
            with open(self.marker, "w") as f:
                f.write(tempfile.gettempdir())  # the killed actor's scratch folder, which it cannot remove
            threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGKILL)).start()
        return self.inner.run(item)

    def close(self):
        self.inner.close()


def build_kill_once(inner, target, marker, **dirs):
    return KillOnce(inner.build(*inner.args, **dirs), target, marker)


class KillingRayBackend(RayBackend):
    def __init__(self, workers, target, marker):
        super().__init__(workers)
        self.target, self.marker = target, marker

    def map(self, spec, items):
        wrapped = WorkerSpec(build_kill_once, (spec, self.target, self.marker), spec.dirs, spec.max_retries)
        return super().map(wrapped, items)


def test_worker_killed_mid_episode_every_episode_recorded_once(tmp_path):
    marker = str(tmp_path / "killed")
    cfg = replace(COLLECT, episodes=4, max_episode_s=2.0)
    rep = collect(tmp_path / "repo", cfg, progress=False, backend=KillingRayBackend(2, 41, marker))
    assert os.path.exists(marker) and rep.retries >= 1
    assert [e.seed for e in rep.episodes] == [40, 41, 42, 43]
    ids = [e.episode_id for e in rep.episodes]
    assert None not in ids and len(set(ids)) == 4
    contents = episode_contents(tmp_path / "repo")  # asserts: no seed twice, repository check clean
    assert sorted(contents) == [40, 41, 42, 43]
    assert not list((tmp_path / "repo").rglob("*.partial"))
    left = Path(open(marker).read())  # the killed actor's folder (its half-written scratch repository inside)
    assert left.name.startswith("teleskill-worker-") and not left.exists() and not left.parent.exists()


def test_collect_cli_on_ray_and_eval_flags_reach_the_backend(ckpt, tmp_path):
    from typer.testing import CliRunner

    from teleskill.cli import app

    res = CliRunner().invoke(app, ["collect", "--task", "pick_place", "--episodes", "2", "--workers", "2",
                                   "--backend", "ray", "--repo", str(tmp_path / "repo"), "--seed", "7",
                                   "--image-size", "16", "--max-episode-s", "0.5"])
    assert res.exit_code == 0, res.output
    last = json.loads(res.output.strip().splitlines()[-1])
    assert last["episodes"] == 2 and last["retries"] == 0
    with Repository(tmp_path / "repo") as repo:
        assert sorted(r.seed for r in repo.episodes()) == [7, 8]
    runner = CliRunner()
    bad = runner.invoke(app, ["eval", "--policy", ckpt, "--out", str(tmp_path / "e1"), "--backend", "spark"])
    assert bad.exit_code == 1 and "local, ray" in bad.output
    bad = runner.invoke(app, ["eval", "--policy", ckpt, "--out", str(tmp_path / "e2"), "--backend", "ray",
                              "--checkpoint-via", "nfs"])
    assert bad.exit_code == 1 and "object_store, shared" in bad.output

"""collect: parallel workers, images in the repository, deterministic seeds, resumable."""

import numpy as np

from teleskill.data.repository import Repository
from teleskill.operator.collect import CollectConfig, collect


def test_collect_parallel_and_resumable(tmp_path):
    root = tmp_path / "repo"
    cfg = CollectConfig(task="pick_place", episodes=2, workers=2, seed=10, image_size=32)
    rep = collect(root, cfg, progress=False)
    assert [e.seed for e in rep.episodes] == [10, 11]
    assert all(e.success for e in rep.episodes)
    with Repository(root) as repo:
        rows = repo.episodes(task="pick_place", source="scripted")
        assert sorted(r.seed for r in rows) == [10, 11]
        ep = repo.load(rows[0].id)
        assert ep.images["rear"].shape[1:] == (32, 32, 3) and ep.images["front"].dtype == np.uint8
        assert ep.done[-1] and ep.action.shape[1] == 9
        assert rows[0].success is True
        first_actions = ep.action.copy()
        first_seed = rows[0].seed
    # a second run continues: only the missing seed 12 is collected (one worker, in-process)
    rep2 = collect(root, CollectConfig(task="pick_place", episodes=3, workers=1, seed=10, image_size=32),
                   progress=False)
    assert rep2.skipped_seeds == [10, 11] and [e.seed for e in rep2.episodes] == [12]
    # deterministic for a seed: re-collecting seed 10 elsewhere gives the same actions
    rep3 = collect(tmp_path / "other", CollectConfig(task="pick_place", episodes=1, workers=1, seed=first_seed,
                                                     image_size=32), progress=False)
    with Repository(tmp_path / "other") as other:
        again = other.load(other.episodes()[0].id).action
    assert rep3.episodes[0].steps == len(again)
    np.testing.assert_allclose(again, first_actions, atol=1e-9)


def test_failure_flags_name_the_latched_failures_not_progress():
    from types import SimpleNamespace

    from teleskill.operator.collect import evaluation_info, failure_flags
    from teleskill.sim.tasks.base import TaskStatus

    status = TaskStatus(success=False, failure="beads_spilled", beads_spilled=0.24,
                        flags={"bottle_lifted": True, "bottle_dropped": False, "beads_spilled": True})
    wc = SimpleNamespace(evaluate=lambda: status, safety_events=[],
                         task=SimpleNamespace(failure_flags=("bottle_dropped", "bottle_fallen", "beads_spilled")))
    ok, info = evaluation_info(wc)
    assert not ok and failure_flags(info) == ["beads_spilled"]
    status.success, status.failure, status.object_in_target = True, None, True
    assert failure_flags(evaluation_info(wc)[1]) == ["beads_spilled"]  # latched history stays visible
    status.flags["beads_spilled"] = False
    assert failure_flags(evaluation_info(wc)[1]) == []  # a success names no progress flag as a failure


class _LastFirst:
    """A backend whose workers finish in reverse order (the in-process backend, results held and reversed)."""

    name, workers, retries = "local", 1, 0

    def map(self, spec, items):
        from teleskill.parallel.local import LocalBackend

        yield from reversed(list(LocalBackend(1).map(spec, items)))


def test_episode_ids_follow_seed_order_whatever_order_workers_finish_in(tmp_path):
    rep = collect(tmp_path / "repo", CollectConfig(task="pick_place", episodes=3, workers=1, seed=20, image_size=32,
                                                   max_episode_s=1.0, keep_failed=True),
                  progress=False, backend=_LastFirst())
    with Repository(tmp_path / "repo") as repo:
        rows = sorted(repo.episodes(task="pick_place"), key=lambda r: r.id)
        assert [r.seed for r in rows] == [20, 21, 22]  # ids 1, 2, 3 in seed order, not arrival order
    assert sorted(e.episode_id for e in rep.episodes) == [r.id for r in rows]


def test_the_operators_plan_is_part_of_the_collect_config():
    from teleskill.config import apply_overrides

    cfg = apply_overrides(CollectConfig(), ["planner.grasp_dwell_s=0.3", "planner.pouring.approach_back_m=0.08"])
    assert cfg.planner.grasp_dwell_s == 0.3 and cfg.planner.pouring.approach_back_m == 0.08


def test_a_multi_skill_episode_records_its_own_sub_task(tmp_path):
    """The sub-task in an episode's metadata is the one its own reset drew (it once named the previous episode's)."""
    from teleskill.data.dataset import episode_task
    from teleskill.sim import make_workcell

    cfg = CollectConfig(task="multi_skill", episodes=4, workers=1, seed=0, image_size=16, cameras=("front",))
    collect(tmp_path / "repo", cfg, progress=False)
    wc = make_workcell("multi_skill", seed=0)
    try:
        drawn = []
        for seed in range(4):
            wc.reset(seed)
            drawn.append(wc.task_name)
    finally:
        wc.close()
    assert len(set(drawn)) == 2, "seeds 0-3 should draw both sub-tasks, or the test shows nothing"
    with Repository(tmp_path / "repo") as repo:
        rows = sorted(repo.episodes(task="multi_skill"), key=lambda r: r.seed)
        assert [r.seed for r in rows] == [0, 1, 2, 3]
        assert [r.metadata["sub_task"] for r in rows] == drawn
        assert [episode_task(r) for r in rows] == drawn
        # what the operator did agrees: only pick-and-place releases its object (grip +1 -> -1) before the end
        shows = []
        for r in rows:
            g = repo.load(r.id, cameras=[]).action[:, 7]
            shows.append("pick_place" if np.any((g[:-1] > 0) & (g[1:] < 0)) else "pouring")
        assert shows == drawn

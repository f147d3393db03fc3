"""``data replay``: a recorded episode's actions, re-run in the simulator, reproduce its TCP motion."""

import numpy as np

from teleskill.data import Repository, Step
from teleskill.data.video import count_frames
from teleskill.sim.replay import replay_episode


def test_replay_reproduces_recorded_motion_and_writes_video(tmp_path):
    from teleskill.sim import make_workcell
    from teleskill.teleop.execute import ActionExecutor, ExecutorConfig

    wc = make_workcell("pouring", seed=3)
    robot, ex = wc.robot, ActionExecutor(ExecutorConfig())
    repo = Repository(tmp_path / "repo")
    with repo.begin_episode("pouring", "scripted", seed=3) as w:
        for t in range(20):
            st = robot.state()
            action = np.zeros(9)
            action[0], action[1] = 0.03, -0.02 * (t > 10)  # dpos [m/s]
            action[6], action[7] = 1.0, -1.0  # identity rotation action, open
            w.append(Step(images={}, state=st.vector(), action=action, timestamp=1000.0 + t / 30))
            cmd = ex.command(action, st)
            robot.speed_j(cmd.qd)
            robot.set_gripper(cmd.gripper_target)
            robot.sync()
        eid = w.save(True)
    res = replay_episode(repo, eid, video=tmp_path / "replay.mp4", video_size=(96, 128))
    moved = np.linalg.norm(res.recorded_tcp[-1] - res.recorded_tcp[0])
    assert moved > 0.005
    assert res.max_error_m < 0.1 * moved
    assert res.video_frames == 20 and count_frames(tmp_path / "replay.mp4") == 20


def test_schema_1_file_without_hold_reads_as_never_held(tmp_path):
    """A file written before per-step ``hold`` (schema 1) still loads; every step reads as not held."""
    import h5py

    from teleskill.data.episode_file import read_episode
    from teleskill.data.synthetic import synthetic_steps

    repo = Repository(tmp_path / "repo")
    with repo.begin_episode("pouring", "teleop", seed=1) as w:
        steps = list(synthetic_steps(4, cameras=()))
        steps[2].hold = True
        for s in steps:
            w.append(s)
        eid = w.save(True)
    path = repo.path_of(eid)
    assert read_episode(path).hold.tolist() == [False, False, True, False]
    with h5py.File(path, "a") as f:  # make it a schema-1 file
        del f["hold"]
        f.attrs["schema_version"] = 1
    ep = read_episode(path)
    assert ep.info.schema_version == 1 and ep.hold.dtype == bool and ep.hold.tolist() == [False] * 4

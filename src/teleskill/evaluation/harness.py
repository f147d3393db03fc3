"""Seeded evaluation trials in parallel worker processes (``teleskill eval``).

Trial ``i`` of an arm uses seed ``seed + i`` for the workcell, the policy's dropout masks and the
supervisor, so two arms of a comparison (CSI on / off, static / dynamic, ...) face the same episodes.
Each worker (a local process or a Ray actor, :mod:`teleskill.parallel`) builds its own workcell, policy
and supervisor once and runs whole trials with one torch thread; the checkpoint travels to it. Videos of selected trials are re-run with the same seed in
the calling process with the front camera rendered (:mod:`teleskill.evaluation.video`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from teleskill.config import Config, num
from teleskill.errors import ConfigError
from teleskill.evaluation.results import EvalResult, TrialResult, software_info, write_json
from teleskill.evaluation.summary import summarise
from teleskill.inference.config import InferenceConfig
from teleskill.sim.config import SimConfig
from teleskill.sim.tasks.registry import check_task_name

VIDEO_KINDS = ("first_success", "first_failure")


@dataclass
class EvalConfig(Config):
    """One evaluation arm.

    Attributes:
        policy: checkpoint directory.
        task: ``pouring``, ``pick_place`` or ``multi_skill``.
        trials: number of trials.
        seed: seed of trial 0 (trial i uses ``seed + i``).
        dynamic: scripted disturbances move the target object during the episode.
        csi: conservative skill inference on (ours) or off (ablation, see :mod:`.policies`).
        supervisor: a simulated human supervisor watches and takes over.
        help_requests: the policy may request help.
        reaction_delay_s: the supervisor's reaction delay [s].
        workers: parallel worker processes (Ray: actors of one CPU).
        backend: ``local`` (processes on this machine) or ``ray`` (:mod:`teleskill.parallel`).
        ray_address: ``ray`` only: ``auto`` joins a running cluster; empty starts a local Ray runtime.
        checkpoint_via: ``ray`` only: ``object_store`` ships the checkpoint to the workers; ``shared``
            passes its path (it must exist on every node).
        inference: conservative skill inference settings (``csi`` and ``help_enabled`` follow ``csi`` and
            ``help_requests``; ``eps`` from the checkpoint's calibration unless set).
        max_duration_s: episode time cap [s] (simulation time).
        camera: the camera the policy sees; empty = the checkpoint's (the one it was trained on).
        allow_camera_mismatch: run even when ``camera`` differs from the checkpoint's.
        sim: simulator settings (``--set sim.pick_place.fruit_x=[0.3, 0.34]``).
        record_size: (height, width) at which the policy camera is rendered [px] (then resized to the model).
        high_xi_hat_threshold: fixed xi_hat threshold of "high uncertainty" (> 0), or 0 for the quantile rule.
        high_quantile: quantile of the arm's robot-tick xi_hat used as that threshold when the fixed one is 0.
        videos: which trials to film: ``first_success``, ``first_failure``.
        video_size: (height, width) of the front-camera video [px].
        progress: show a progress bar.
    """

    policy: str = ""
    task: str = "pouring"
    trials: int = num(10, ge=1, le=1_000_000)
    seed: int = num(0, ge=0)
    dynamic: bool = False
    csi: bool = True
    supervisor: bool = False
    help_requests: bool = True
    reaction_delay_s: float = num(0.15, ge=0.0, le=60.0)
    workers: int = num(2, ge=1, le=256)
    backend: str = "local"
    ray_address: str = ""
    checkpoint_via: str = "object_store"
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    max_duration_s: float = num(25.0, gt=0.0, le=86400.0)
    camera: str = ""
    allow_camera_mismatch: bool = False
    sim: SimConfig = field(default_factory=SimConfig)
    record_size: tuple[int, int] = num((96, 96), ge=8, le=4096)
    high_xi_hat_threshold: float = num(0.0, ge=0.0, le=1.0)
    high_quantile: float = num(0.8, gt=0.0, lt=1.0)
    videos: list[str] = field(default_factory=list)
    video_size: tuple[int, int] = num((240, 320), ge=16, le=4096)
    progress: bool = True

    def check(self) -> None:
        check_task_name(self.task)
        bad = set(self.videos) - set(VIDEO_KINDS)
        if bad:
            raise ConfigError(f"unknown video selection {sorted(bad)}; use {', '.join(VIDEO_KINDS)}")
        if not self.inference.csi and self.csi:
            raise ConfigError("inference.csi=false is overridden by the arm's csi (on): turn CSI off with "
                              "--csi off (or --set csi=false)")


def resolve_policy(config: EvalConfig) -> EvalConfig:
    """``config`` with the checkpoint checked and ``camera`` resolved from it (:func:`observation_camera`).

    Raises:
        ConfigError: no checkpoint, a missing one, or a camera other than the checkpoint's.
    """
    from teleskill.skills.checkpoint import observation_camera

    if not config.policy:
        raise ConfigError("no policy checkpoint given; pass --policy CKPT (a `teleskill train` output directory)")
    if not Path(config.policy).is_dir():
        raise ConfigError(f"policy checkpoint {config.policy} does not exist; train one with `teleskill train`")
    camera = observation_camera(config.policy, config.camera, config.allow_camera_mismatch)
    return dataclasses.replace(config, camera=camera)


class TimedWorkcell:
    """A workcell proxy that notes the simulation time at every :meth:`evaluate` call (once per tick).

    Args:
        workcell: a :class:`teleskill.sim.SimWorkcell`.
    """

    def __init__(self, workcell: Any) -> None:
        self._wc = workcell
        self.tick_time: list[float] = []
        self.onsets: dict[str, float] = {}  # the task's failure-event onsets [s] at the last evaluate

    def __getattr__(self, name: str) -> Any:
        return getattr(self._wc, name)

    def reset(self, seed: int | None = None) -> Any:
        self.tick_time = []
        self.onsets = {}
        return self._wc.reset(seed)

    def evaluate(self) -> Any:
        self.tick_time.append(float(self._wc.time))
        status = self._wc.evaluate()
        self.onsets = dict(getattr(status, "onsets", None) or {})
        return status


class TrialRunner:
    """One workcell + policy (+ supervisor): runs seeded trials of one arm back to back.

    Args:
        config: the arm.
        hub: optional console-hub-like object handed to the rollout (used for videos).
    """

    def __init__(self, config: EvalConfig, hub: Any = None) -> None:
        from teleskill.autonomy.rollout import Rollout, RolloutConfig
        from teleskill.evaluation.policies import build_policy
        from teleskill.sim import make_workcell

        config = resolve_policy(config)
        self.config = config
        self.workcell = make_workcell(config.task, config=config.sim, seed=config.seed,
                                      dynamic=config.dynamic)
        self.timed = TimedWorkcell(self.workcell)
        control_hz = 1.0 / self.workcell.robot.control_period_s
        self.policy = build_policy(config.policy, config.csi, config.help_requests, config.inference, control_hz,
                                   workcell=self.workcell)
        self.supervisor = None
        if config.supervisor:
            from teleskill.operator.human_factors import HumanFactors
            from teleskill.operator.supervisor import Supervisor

            self.supervisor = Supervisor(self.workcell, HumanFactors(reaction_delay_s=config.reaction_delay_s),
                                         task=config.task, seed=config.seed)
        rc = RolloutConfig(max_duration_s=config.max_duration_s, record_size=tuple(config.record_size),
                           camera=config.camera)
        self.rollout = Rollout(self.timed, self.policy, supervisor=self.supervisor, config=rc, hub=hub)

    def run(self, index: int) -> TrialResult:
        """Run trial ``index`` (seed ``config.seed + index``); the robot is stopped at the end."""
        seed = self.config.seed + index
        t0 = time.perf_counter()
        res = self.rollout.run(seed)
        robot = self.workcell.robot
        info = self.workcell.task_info()
        required = str(info.get("mode", res.mode_sequence[0] if res.mode_sequence else ""))
        start = res.mode_sequence[0] if res.mode_sequence else ""
        need = bool(required and start != required)
        estopped = bool(getattr(robot, "estopped", False))
        failure = res.failure
        if failure and estopped:  # a latched emergency stop: name it by its event kind, not its detail text
            kind = res.safety_events[0]["kind"] if res.safety_events else "emergency_stop"
            failure = f"estop: {kind}"
        elif failure and failure.startswith("error:"):
            failure = failure.split(":", 2)[0] + ": " + failure.split(":", 2)[1].strip()
        return TrialResult(
            index=index, seed=seed, task=res.task or self.config.task, start_mode=start, required_mode=required,
            transition_needed=need, transition_ok=(required in res.mode_sequence) if need else None,
            success=bool(res.success), failure=None if res.success else failure,
            diverged=bool(res.safety_events) or estopped, safety_events=res.safety_events,
            duration_s=float(res.duration_s), steps=res.steps, robot_steps=res.robot_steps,
            correction_steps=res.correction_steps, takeovers=res.takeovers, handbacks=res.handbacks,
            help_requests=res.help_requests, mode_sequence=list(res.mode_sequence), events=list(res.events),
            tick_time=list(self.timed.tick_time), xi=list(res.xi), xi_hat=list(res.xi_hat),
            speed_factor=list(res.speed_factor), tcp_speed=list(res.tcp_speed), actor=list(res.actor),
            wall_s=time.perf_counter() - t0, onsets=dict(self.timed.onsets), decisions=list(res.decisions),
        )

    def close(self) -> None:
        self.workcell.close()


class EvalWorker:
    """A :class:`TrialRunner` with one torch thread (restored by :meth:`close`), the parallel worker of ``eval``.

    Args:
        config: the arm.
        policy: where this worker reads the checkpoint (the driver's ``config.policy``, or its copy).
    """

    def __init__(self, config: EvalConfig, policy: str) -> None:
        import torch

        self._threads = torch.get_num_threads()
        torch.set_num_threads(1)  # the same arithmetic in every process, so outcomes match across backends
        self.runner = TrialRunner(replace(config, policy=policy))

    def run(self, index: int) -> TrialResult:
        return self.runner.run(index)

    def close(self) -> None:
        import torch

        self.runner.close()
        torch.set_num_threads(self._threads)


def run_arm(config: EvalConfig, indices: list[int] | None = None, backend: Any = None) -> Any:
    """Run the trials of one arm on ``config.backend`` (or ``backend``, a :class:`teleskill.parallel.Backend`).

    Returns:
        A :class:`teleskill.parallel.TrialRun` whose results are the trial records ordered by index.
    """
    from teleskill.parallel import WorkerSpec, make_backend, run_trials

    idx = list(range(config.trials)) if indices is None else list(indices)
    if backend is None:
        backend = make_backend(config.backend, config.workers, config.ray_address, config.checkpoint_via)
    desc = f"eval {config.task}{' dyn' if config.dynamic else ''} csi={'on' if config.csi else 'off'}"
    return run_trials(idx, WorkerSpec(EvalWorker, (config,), {"policy": config.policy}), backend, desc=desc,
                      unit="trial", progress=config.progress,
                      postfix=lambda out: {"success": f"{sum(t.success for t in out)}/{len(out)}"})


def run_trials(config: EvalConfig, indices: list[int] | None = None) -> list[TrialResult]:
    """The trial records of one arm ordered by index (see :func:`run_arm`)."""
    return run_arm(config, indices).results


def evaluate(config: EvalConfig, out_dir: str | Path | None = None, backend: Any = None) -> EvalResult:
    """Run one arm, summarise it, film the selected trials and write ``out_dir/results.json``.

    Args:
        config: the arm.
        out_dir: output folder (results.json, videos/), or None to write nothing.
        backend: a :class:`teleskill.parallel.Backend` instead of ``config.backend``.

    Returns:
        The :class:`EvalResult`.
    """
    from teleskill.parallel import TrialsInterrupted

    config = resolve_policy(config)
    t0 = time.perf_counter()
    try:
        run = run_arm(config, backend=backend)
    except TrialsInterrupted as e:  # keep the finished trials beside the (absent) results.json
        if out_dir is not None:
            done = sorted(e.finished.values(), key=lambda t: t.index)
            write_json(Path(out_dir) / "results.partial.json",
                       {"config": dataclasses.asdict(config), "interrupted": True, "retries": e.retries,
                        "trials": [dataclasses.asdict(t) for t in done]})
        raise
    trials = run.results
    wall = time.perf_counter() - t0
    summary = summarise(trials, config.high_xi_hat_threshold, config.high_quantile)
    result = EvalResult(config=dataclasses.asdict(config), software=software_info(), trials=trials, summary=summary,
                        wall_s=wall, trials_per_minute=60.0 * len(trials) / max(wall, 1e-9), retries=run.retries)
    if out_dir is not None and config.videos:
        from teleskill.evaluation.video import film_trials

        result.videos = film_trials(config, trials, Path(out_dir) / "videos", TrialRunner)
    if out_dir is not None:
        write_json(Path(out_dir) / "results.json", result.to_dict())
    return result


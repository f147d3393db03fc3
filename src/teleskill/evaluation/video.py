"""Front-camera mp4 videos of evaluation trials with an uncertainty overlay (PyAV via :mod:`teleskill.data.video`).

A trial is filmed by re-running it with the same seed in the calling process, with a
:class:`VideoHub` in place of the live console: the rollout calls it once per control tick, and it
renders the workcell's front camera and draws a bar of ``xi_hat`` (green -> red), the speed factor,
who is in control, and the last take-over / help-request event. One video frame per control tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.evaluation.results import TrialResult

#: an event stays written on the video this long [s].
EVENT_SHOW_S = 1.5


def overlay(image: np.ndarray, xi_hat: float | None, speed_factor: float | None, controller: str,
            t: float, note: str = "") -> np.ndarray:
    """Draw the uncertainty overlay on a uint8 RGB image (H, W, 3); returns a new image.

    A bar across the top whose length is ``xi_hat`` (0..1, grey when unknown), a text line with
    ``xi_hat``, the speed factor, the controller and the time [s], and ``note`` (an event) below it.
    """
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(image))
    d = ImageDraw.Draw(img)
    w = img.width
    bar_h = max(6, img.height // 24)
    d.rectangle([0, 0, w - 1, bar_h], fill=(40, 40, 40))
    if xi_hat is not None and math.isfinite(xi_hat):
        x = float(np.clip(xi_hat, 0.0, 1.0))
        colour = (int(255 * min(1.0, 2 * x)), int(255 * min(1.0, 2 * (1 - x))), 0)
        d.rectangle([0, 0, int(round(x * (w - 1))), bar_h], fill=colour)
        text = f"xi_hat {xi_hat:.2f}  speed x{speed_factor:.2f}  {controller}  t={t:.1f}s"
    else:
        text = f"xi_hat --  {controller}  t={t:.1f}s"
    d.text((3, bar_h + 2), text, fill=(255, 255, 255))
    if note:
        d.text((3, bar_h + 14), note, fill=(255, 220, 0))
    return np.asarray(img)


class VideoHub:
    """Stands in for the console hub during a filmed re-run: one overlaid front-camera frame per tick.

    Args:
        workcell: the :class:`teleskill.sim.SimWorkcell` being filmed.
        writer: an object with ``write(image)`` (e.g. :class:`teleskill.data.video.Mp4Writer`).
        size: (height, width) of the frames [px].
        camera: the camera to film.
    """

    paused = False

    def __init__(self, workcell: Any, writer: Any, size: tuple[int, int], camera: str = "front") -> None:
        self.workcell, self.writer, self.size, self.camera = workcell, writer, size, camera
        self.events: list[tuple[float, str]] = []
        self.frames = 0

    def publish_event(self, kind: str, t: float, detail: dict | None = None) -> None:
        if kind in ("takeover", "handback", "help_request"):
            self.events.append((t, kind.replace("_", " ")))

    def publish_tick(self, t: float, *, xi_hat: float | None, speed_factor: float | None, mode: str, gripper: float,
                     controller: str, episode: int = 0, round_index: int = 0, task: str = "") -> None:
        note = next((k for te, k in reversed(self.events) if t - te <= EVENT_SHOW_S), "")
        img = self.workcell.render(camera=self.camera, height=self.size[0], width=self.size[1])
        self.writer.write(overlay(img, xi_hat, speed_factor, controller, t, note.upper()))
        self.frames += 1

    def publish_frame(self, image: np.ndarray, t: float) -> None:
        """The policy camera's frame: not filmed."""


def pick_trials(trials: list[TrialResult], kinds: list[str]) -> dict[str, TrialResult]:
    """The trials to film: ``first_success`` / ``first_failure`` (lowest index) when they exist."""
    out: dict[str, TrialResult] = {}
    for kind in kinds:
        want = kind == "first_success"
        hit = next((t for t in trials if bool(t.success) == want), None)
        if hit is not None:
            out[kind] = hit
    return out


def film_trials(config: Any, trials: list[TrialResult], out_dir: Path, make_runner: Callable[[Any], Any]) -> dict[str, Any]:
    """Re-run and film the trials selected by ``config.videos``.

    Args:
        config: the arm's :class:`teleskill.evaluation.harness.EvalConfig`.
        trials: the arm's trial records.
        out_dir: folder of the mp4 files.
        make_runner: ``make_runner(config)`` -> the harness's ``TrialRunner`` (passed in, so this module
            does not import the harness that calls it).

    Returns:
        kind -> ``{"path", "index", "seed", "frames", "reproduced"}`` (``reproduced``: the re-run's outcome
        equals the recorded trial's).
    """
    import torch

    from teleskill.data.video import Mp4Writer

    chosen = pick_trials(trials, list(config.videos))
    if not chosen:
        return {}
    h, w = (int(v) // 2 * 2 for v in config.video_size)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in the workers, so the re-run reproduces the trial
    out: dict[str, Any] = {}
    try:
        for kind, trial in chosen.items():
            path = out_dir / f"{kind}_seed{trial.seed}.mp4"
            runner = make_runner(config)
            try:
                fps = 1.0 / runner.workcell.robot.control_period_s
                with Mp4Writer(path, fps, h, w) as writer:
                    hub = VideoHub(runner.workcell, writer, (h, w))
                    runner.rollout.hub = hub
                    again = runner.run(trial.index)
                out[kind] = {"path": str(path), "index": trial.index, "seed": trial.seed, "frames": hub.frames,
                             "reproduced": again.outcome() == trial.outcome()}
            finally:
                runner.close()
    finally:
        torch.set_num_threads(threads)
    return out

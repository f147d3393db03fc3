"""Several cameras as one observation: a *view set* such as ``"wrist+front"``.

A policy camera name may join camera names with ``+``. Its frame is the views side by side, left to right in the
order named, each resized to the same (h, w): a (h, n * w, 3) uint8 RGB image. The HSN splits it again
(``HSNConfig.views``, :class:`teleskill.skills.multi_view.MultiViewEncoder`), encodes each view with one shared
encoder and concatenates the features, so one network sees the gripper's close-up and the workspace at once (the
paper's "multiple cameras for observation", left as future work there).

Pure NumPy; no renderer or device here: :func:`compose_views` takes the views' frames however they were obtained.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from teleskill.cameras.resize import resize_frames

SEPARATOR = "+"


def view_names(camera: str) -> tuple[str, ...]:
    """The cameras of a policy camera name: ``"wrist+front"`` -> ``("wrist", "front")``; ``"rear"`` -> ``("rear",)``."""
    names = tuple(n.strip() for n in str(camera).split(SEPARATOR))
    if not names or any(not n for n in names):
        raise ValueError(f"camera {camera!r}: expected a name or names joined by {SEPARATOR!r}, e.g. 'wrist+front'")
    if len(set(names)) != len(names):
        raise ValueError(f"camera {camera!r} names a view twice")
    return names


def compose_views(frames: Sequence[np.ndarray], size: tuple[int, int] | None = None) -> np.ndarray:
    """Views side by side: frames of shape (..., h_i, w_i, 3) -> (..., h, n * w, 3).

    Each view is resized to ``size`` = (h, w) [px] (default: the first view's size); one leading time axis
    (T, h, w, 3) or none (h, w, 3) is accepted, the same for every view.
    """
    if not frames:
        raise ValueError("compose_views needs at least one view")
    arrs = [np.asarray(f) for f in frames]
    single = arrs[0].ndim == 3
    if any(a.ndim != arrs[0].ndim or a.ndim not in (3, 4) or a.shape[-1] != 3 for a in arrs):
        raise ValueError(f"views must all be (h, w, 3) or all (T, h, w, 3) RGB, got {[a.shape for a in arrs]}")
    seq = [a[None] if single else a for a in arrs]
    if len({len(a) for a in seq}) != 1:
        raise ValueError(f"views have different frame counts: {[len(a) for a in seq]}")
    hw = tuple(size) if size is not None else tuple(seq[0].shape[1:3])
    out = np.concatenate([resize_frames(np.ascontiguousarray(a, dtype=np.uint8), hw) for a in seq], axis=2)
    return out[0] if single else out


def view_frames(images: Mapping[str, np.ndarray], camera: str, size: tuple[int, int] | None = None) -> np.ndarray:
    """The frames of policy camera ``camera`` from recorded ``images`` (camera name -> (T, H, W, 3)).

    A name recorded as it is (a single camera, or a view set recorded whole by a rollout) is returned as recorded,
    resized to ``size`` = (h, w) of the *whole* frame when given; a view set is otherwise composed from its
    cameras, each view resized to (h, w / n). Raises KeyError naming the missing camera.
    """
    if camera in images:
        frames = np.asarray(images[camera])
        return frames if size is None else resize_frames(frames, tuple(size))
    names = view_names(camera)
    missing = [n for n in names if n not in images]
    if missing:
        raise KeyError(f"camera {missing[0]!r} (of {camera!r}) not recorded; recorded: {sorted(images)}")
    view = None
    if size is not None:
        h, w = size
        if w % len(names):
            raise ValueError(f"image width {w} px does not split into {len(names)} views of {camera!r}")
        view = (h, w // len(names))
    return compose_views([images[n] for n in names], view)


def render_views(render: Callable[[str, int | None, int | None], np.ndarray], camera: str,
                 height: int | None = None, width: int | None = None) -> np.ndarray:
    """Render policy camera ``camera`` with ``render(name, height, width)`` (one camera): a view set's frame is
    its views, each rendered at (height, width), side by side: (height, n * width, 3)."""
    names = view_names(camera)
    if len(names) == 1:
        return render(names[0], height, width)
    return compose_views([render(n, height, width) for n in names])

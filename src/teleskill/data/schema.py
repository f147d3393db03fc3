"""What one recorded step and one episode file hold: the :class:`Step` record and the HDF5 schema.

HDF5 layout of ``ep_NNNNNN.h5`` (schema version :data:`SCHEMA_VERSION`), T steps::

    /                      attrs: schema_version, episode_id, task, source, round, seed, control_hz,
                                  achieved_hz, ticks_over_budget, max_dt_s, mode_sequence (JSON),
                                  software_version, created_unix, metadata (JSON), cameras (JSON),
                                  complete (set last, just before the file is closed)
    /images/<camera>       (T, H, W, 3) uint8, chunked one frame per chunk, gzip; attr channel_order "RGB"
    /state                 (T, 16) float64   teleskill.spaces state
    /action                (T, 9)  float64   teleskill.spaces action
    /done                  (T,)    bool
    /timestamp             (T,)    float64   wall clock [s]
    /sim_time              (T,)    float64   simulation time [s], NaN when not given
    /actor                 (T,)    int8      index into attr actor_names (JSON list, :data:`ACTORS`)
    /clipped               (T, 6)  bool      constraint clipping x, y, z, alpha, beta, gamma
    /xi, /xi_hat, /speed_factor (T,) float64 skill uncertainty, normalised uncertainty, speed factor
                                              (NaN where the robot did not act)
    /intervention          (T,)    bool      the step belongs to a human intervention
    /hold                  (T,)    bool      the teleop step held (zero velocity commanded; ``action`` is the hold
                                              action: zero dpos, identity rotation, the gripper kept, no mode
                                              change). Added in schema version 2; a version-1 file reads as
                                              all False (version-1 files recorded no held ticks)

The success label is not in the file (the file is immutable once saved, so its checksum stays
valid): it lives in the catalog and in a sidecar ``ep_NNNNNN.labels.json`` written atomically.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from teleskill.errors import DataError
from teleskill.spaces import ACTION_DIM, STATE_DIM, STATE_SLICES, mode_from_one_hot

SCHEMA_VERSION = 2
#: who produced a step's action.
ACTORS: tuple[str, ...] = ("operator", "robot", "correction")
#: how an episode was produced.
SOURCES: tuple[str, ...] = ("teleop", "correction", "autonomous", "scripted")
#: order of the six constraint-clipping flags.
CLIP_AXES: tuple[str, ...] = ("x", "y", "z", "alpha", "beta", "gamma")
CHANNEL_ORDER = "RGB"
#: an interval between two steps longer than (1 + this) control periods counts as over budget.
OVER_BUDGET_TOLERANCE = 0.05
#: per-step datasets (other than images) and their dtypes.
STEP_FIELDS: dict[str, np.dtype] = {
    "state": np.dtype(np.float64),
    "action": np.dtype(np.float64),
    "done": np.dtype(bool),
    "timestamp": np.dtype(np.float64),
    "sim_time": np.dtype(np.float64),
    "actor": np.dtype(np.int8),
    "clipped": np.dtype(bool),
    "xi": np.dtype(np.float64),
    "xi_hat": np.dtype(np.float64),
    "speed_factor": np.dtype(np.float64),
    "intervention": np.dtype(bool),
    "hold": np.dtype(bool),
}
#: per-step datasets added after schema version 1 -> the value of every step of a file without them.
STEP_FIELD_DEFAULTS: dict[str, object] = {"hold": False}


@dataclass
class Step:
    """One control tick as recorded.

    Attributes:
        images: camera name -> image, uint8 (H, W, 3), RGB.
        state: the 16-d state (:mod:`teleskill.spaces`), shape (16,).
        action: the 9-d action (:mod:`teleskill.spaces`), shape (9,).
        timestamp: wall-clock time of the tick [s] (e.g. ``time.time()``); strictly increasing.
        done: episode-end flag (the last step of a finished episode).
        actor: ``"operator"``, ``"robot"`` or ``"correction"``.
        clipped: constraint clipping flags (x, y, z, alpha, beta, gamma), shape (6,).
        xi: skill uncertainty when the robot acts, NaN otherwise.
        xi_hat: normalised uncertainty in [0, 1] when the robot acts, NaN otherwise.
        speed_factor: action scale ``1 / (1 + xi_hat)`` when the robot acts, NaN otherwise.
        intervention: the step belongs to a human intervention (takeover).
        sim_time: simulation time [s], or None on hardware.
        hold: the teleop step held this tick (zero joint velocity commanded, e.g. ``ik_jump`` or a released
            dead man while the arm still decelerates); ``action`` is then the hold action.
    """

    images: dict[str, np.ndarray]
    state: np.ndarray
    action: np.ndarray
    timestamp: float
    done: bool = False
    actor: str = "operator"
    clipped: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=bool))
    xi: float = float("nan")
    xi_hat: float = float("nan")
    speed_factor: float = float("nan")
    intervention: bool = False
    sim_time: float | None = None
    hold: bool = False

    def validate(self) -> None:
        """Raise DataError if the step cannot be recorded faithfully (shapes, dtypes, NaN)."""
        state = np.asarray(self.state)
        action = np.asarray(self.action)
        if state.shape != (STATE_DIM,) or not np.all(np.isfinite(state)):
            raise DataError(
                f"step state must be 16 finite numbers, got shape {state.shape}; the step was not recorded "
                "(hold the robot still and check the robot connection)"
            )
        if action.shape != (ACTION_DIM,) or not np.all(np.isfinite(action)):
            raise DataError(
                f"step action must be 9 finite numbers, got shape {action.shape}; the step was not recorded "
                "(record the null action while the operator is idle)"
            )
        if not np.isfinite(self.timestamp):
            raise DataError("step timestamp is not finite; the step was not recorded")
        if self.actor not in ACTORS:
            raise DataError(f"step actor {self.actor!r} is not one of {ACTORS}")
        if np.asarray(self.clipped).shape != (6,):
            raise DataError(f"step clipped flags must have shape (6,), got {np.asarray(self.clipped).shape}")
        for name, img in self.images.items():
            if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                raise DataError(
                    f"camera {name!r} image must be uint8 (H, W, 3) RGB, got {img.dtype} {img.shape}"
                )


def state_mode(state: np.ndarray) -> str:
    """Configuration mode (``"forward"``/``"downward"``) of a 16-d state, from its one-hot columns."""
    return mode_from_one_hot(np.asarray(state)[STATE_SLICES["mode"]])

"""Report figures (matplotlib, Agg backend): each function writes one PNG and returns its path."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.evaluation.results import TrialResult
from teleskill.evaluation.stats import wilson_interval


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def success_bars(rows: list[dict], path: Path, title: str = "Task success (Wilson 95 % intervals)") -> Path:
    """Grouped success-rate bars with Wilson 95 % error bars and the paper's numbers as markers.

    Args:
        rows: ``{"label", "successes", "trials", "paper"}`` per bar (``paper`` a rate in [0, 1] or None).
        path: PNG to write.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(rows) + 1.5), 3.4))
    x = np.arange(len(rows))
    rate = np.array([r["successes"] / r["trials"] if r["trials"] else math.nan for r in rows])
    ci = np.array([wilson_interval(r["successes"], r["trials"]) for r in rows]).reshape(-1, 2)
    err = np.clip(np.vstack([np.nan_to_num(rate - ci[:, 0]), np.nan_to_num(ci[:, 1] - rate)]), 0.0, None)
    ax.bar(x, np.nan_to_num(rate), yerr=err, capsize=4, color="#4c72b0", label="measured (sim)")
    paper = [(i, r["paper"]) for i, r in enumerate(rows) if r.get("paper") is not None]
    if paper:
        ax.scatter([p[0] for p in paper], [p[1] for p in paper], marker="D", color="#dd8452", zorder=3,
                   label="paper (hardware, n=10)")
    for i, r in enumerate(rows):
        ax.text(i + 0.08, np.nan_to_num(rate[i]) + 0.01, f"{r['successes']}/{r['trials']}", ha="left", va="bottom",
                fontsize=8, color="#222222")
    ax.set_xticks(x, [r["label"] for r in rows], rotation=25, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def xi_hat_trace(trial: TrialResult, path: Path, title: str = "") -> Path:
    """xi_hat and the speed factor over time, take-overs shaded, help requests marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.0, 3.0))
    n = min(len(trial.tick_time), len(trial.xi_hat))
    t = np.asarray(trial.tick_time[:n])
    ax.plot(t, np.asarray(trial.xi_hat[:n]), color="#c44e52", lw=1.2, label="xi_hat")
    ax.plot(t, np.asarray(trial.speed_factor[:n]), color="#55a868", lw=1.0, ls="--", label="speed factor")
    start = None
    for e in trial.events:
        if e["kind"] == "takeover":
            start = e["time"]
        elif e["kind"] == "handback" and start is not None:
            ax.axvspan(start, e["time"], color="#8172b3", alpha=0.2)
            start = None
        elif e["kind"] == "help_request":
            ax.axvline(e["time"], color="#dd8452", lw=1.2, ls=":")
    if start is not None:
        ax.axvspan(start, t[-1] if t.size else start, color="#8172b3", alpha=0.2)
    ax.plot([], [], color="#8172b3", alpha=0.4, lw=6, label="human in control")
    ax.plot([], [], color="#dd8452", ls=":", label="help request")
    for ev in trial.safety_events:
        ax.axvline(ev["time"], color="black", lw=1.0, label=None)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel("time [s]")
    ax.set_title(title or f"trial {trial.index} (seed {trial.seed}, {trial.task}): "
                 f"{'success' if trial.success else trial.failure}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    return _save(fig, path)


def speed_factor_hist(arms: dict[str, list[TrialResult]], path: Path) -> Path:
    """Histogram of the applied speed factor over robot ticks, one series per arm."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.0, 3.0))
    bins = np.linspace(0.5, 1.0, 26)
    for name, trials in arms.items():
        v = np.concatenate([np.asarray(t.speed_factor, dtype=float) for t in trials]) if trials else np.zeros(0)
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(np.clip(v, 0.5, 1.0), bins=bins, alpha=0.55, label=f"{name} (n={v.size})")
    ax.set_xlabel("speed factor 1 / (1 + xi_hat)")
    ax.set_ylabel("robot ticks")
    ax.set_title("Applied speed factor", fontsize=10)
    ax.legend(fontsize=7)
    return _save(fig, path)


def delay_sweep(points: list[dict], path: Path) -> Path:
    """Failures and safety events per trial against the supervisor's reaction delay, CSI on vs off.

    Args:
        points: ``{"delay_s", "csi", "failure_rate", "safety_events_per_trial", "divergences", "trials"}``.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.0))
    for csi, colour in ((True, "#4c72b0"), (False, "#c44e52")):
        pts = sorted((p for p in points if p["csi"] == csi), key=lambda p: p["delay_s"])
        if not pts:
            continue
        d = [p["delay_s"] for p in pts]
        label = f"CSI {'on' if csi else 'off'}"
        axes[0].plot(d, [p["failure_rate"] for p in pts], "o-", color=colour, label=label)
        axes[1].plot(d, [p["divergences"] / max(p["trials"], 1) for p in pts], "o-", color=colour, label=label)
    axes[0].set_ylabel("failure rate")
    axes[1].set_ylabel("divergences per trial")
    for ax in axes:
        ax.set_xlabel("supervisor reaction delay [s]")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7)
    fig.suptitle("Tolerance to human reaction delay", fontsize=10)
    return _save(fig, path)


def rotation_plot(validation: dict, path: Path) -> Path:
    """Input vs constrained alpha/beta/gamma [deg] over the sweep, one row per mode, Table I limits drawn."""
    plt = _plt()
    modes = list(validation["modes"])
    fig, axes = plt.subplots(len(modes), 3, figsize=(10.0, 2.6 * len(modes)), squeeze=False)
    for i, mode in enumerate(modes):
        m = validation["modes"][mode]
        t = np.asarray(m["t"])
        for j, a in enumerate(("alpha", "beta", "gamma")):
            ax = axes[i][j]
            ax.plot(t, m["input"][a], color="#999999", lw=1.0, label="operator")
            ax.plot(t, m["constrained"][a], color="#4c72b0", lw=1.4, label="constrained")
            lo, hi = m["limits"][a]
            ax.axhspan(lo, hi, color="#55a868", alpha=0.12)
            ax.axhline(lo, color="#55a868", ls="--", lw=0.8)
            ax.axhline(hi, color="#55a868", ls="--", lw=0.8, label="Table I limit")
            ax.set_title(f"{mode}: {a} [{lo:g}, {hi:g}] deg", fontsize=9)
            ax.set_ylim(-185, 185)
            if i == len(modes) - 1:
                ax.set_xlabel("time [s]")
            if j == 0:
                ax.set_ylabel("angle [deg]")
    axes[0][0].legend(fontsize=7, loc="lower left")
    return _save(fig, path)


def calibration_size_figure(curves: dict[str, dict], path: Path) -> Path:
    """Delivered false-alarm rate and median lead against the number of calibration successes, one column per
    policy (:func:`teleskill.evaluation.help_check.calibration_size_curve`), mean and 10-90 % range over draws.

    Args:
        curves: title -> curve.
    """
    plt = _plt()
    fig, axes = plt.subplots(2, len(curves), figsize=(3.4 * len(curves), 5.0), squeeze=False)
    for j, (title, c) in enumerate(curves.items()):
        n = c["sizes"]
        for key, colour in (("threshold", "#c44e52"), ("band", "#4c72b0")):
            o = c[key]
            axes[0, j].plot(n, 100 * np.asarray(o["false_alarm_mean"]), "o-", color=colour, label=key)
            axes[0, j].fill_between(n, 100 * np.asarray(o["false_alarm_q10"]), 100 * np.asarray(o["false_alarm_q90"]),
                                    color=colour, alpha=0.2)
            axes[1, j].plot(n, o["lead_mean_s"], "o-", color=colour, label=key)
            axes[1, j].fill_between(n, o["lead_q10_s"], o["lead_q90_s"], color=colour, alpha=0.2)
        a = 100 * c["alpha"]
        axes[0, j].axhline(a, color="k", lw=0.8, ls=":", label="alpha")
        axes[0, j].axhline(a + 3, color="k", lw=0.8, ls="--", label="alpha + 3 pp")
        axes[1, j].axhline(0.5, color="k", lw=0.8, ls="--", label="0.5 s")
        axes[0, j].set_title(f"{title}\n({c['fresh_successes']} fresh successes)", fontsize=8)
        if j == 0:
            axes[0, j].set_ylabel("false alarms on\nfresh successes [%]")
            axes[1, j].set_ylabel("median lead\nbefore onset [s]")
        axes[1, j].set_xlabel("calibration successes")
        axes[0, j].set_ylim(bottom=0)
        axes[1, j].set_ylim(bottom=0)
        axes[0, j].legend(fontsize=6)
    fig.suptitle("What a conformal calibration delivers, against its size (mean, 10-90 % over draws)", fontsize=9)
    return _save(fig, path)

"""The sim CLI: headless snapshots from every camera; the viewer refuses cleanly without a display."""

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from teleskill.cli import app


def test_snapshot_writes_one_png_per_camera(tmp_path):
    res = CliRunner().invoke(app, ["sim", "snapshot", "--task", "pick_place", "--out", str(tmp_path), "--width", "96", "--height", "64"])
    assert res.exit_code == 0, res.output
    pngs = sorted(tmp_path.glob("*.png"))
    assert [p.name for p in pngs] == [f"pick_place_{c}_seed0.png" for c in ("front", "rear", "wrist")]
    for p in pngs:
        img = Image.open(p)
        assert img.size == (96, 64)
        assert len(np.unique(np.asarray(img).reshape(-1, 3), axis=0)) > 20  # a scene, not a blank frame


def test_view_without_display_fails_with_message(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    res = CliRunner().invoke(app, ["sim", "view", "--task", "pouring"])
    assert res.exit_code == 1
    assert "no display" in res.output
    assert "Traceback" not in res.output


def test_snapshot_unknown_task_fails_with_message(tmp_path):
    res = CliRunner().invoke(app, ["sim", "snapshot", "--task", "juggling", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "unknown task" in res.output

"""``teleskill data``: ls, show, check (naming a truncated file), reindex, label, export, import."""

import json

from typer.testing import CliRunner

from teleskill.cli import app
from teleskill.data import Repository
from teleskill.data.synthetic import synthetic_steps

runner = CliRunner()


def _repo(tmp_path, n_eps=2):
    repo = Repository(tmp_path / "repo")
    ids = []
    for i in range(n_eps):
        with repo.begin_episode("pouring", "teleop", round_index=i) as w:
            for s in synthetic_steps(10, cameras=("rear", "front"), hz=25.0):
                w.append(s)
            ids.append(w.save(i == 0))
    return repo, ids


def _run(*args):
    return runner.invoke(app, ["data", *args], env={"COLUMNS": "200"})


def test_ls_show_label(tmp_path):
    repo, ids = _repo(tmp_path)
    root = str(repo.root)
    res = _run("ls", "--repo", root)
    assert res.exit_code == 0, res.output
    assert "2 episode(s)" in res.output and "pouring" in res.output
    res = _run("ls", "--repo", root, "--round", "1")
    assert "1 episode(s)" in res.output
    res = _run("show", str(ids[0]), "--repo", root)
    assert res.exit_code == 0, res.output
    assert "achieved 25.00 Hz of 30.00 Hz" in res.output and "action statistics" in res.output
    assert _run("label", str(ids[1]), "--success", "--repo", root).exit_code == 0
    assert repo.row(ids[1]).success is True
    res = _run("show", "999", "--repo", root)
    assert res.exit_code == 1 and "no episode 999" in res.output


def test_check_names_truncated_file_and_reindex(tmp_path):
    repo, ids = _repo(tmp_path)
    root = str(repo.root)
    assert _run("check", "--repo", root).exit_code == 0
    path = repo.path_of(ids[1])
    with open(path, "r+b") as f:
        f.truncate(1000)
    res = _run("check", "--repo", root)
    assert res.exit_code == 1
    assert path.name in res.output and "unreadable" in res.output
    res = _run("check", "--repo", root, "--reindex")
    assert res.exit_code == 1 and path.name in res.output  # a damaged file is reported, never deleted
    assert path.exists()


def test_export_and_import(tmp_path):
    repo, _ = _repo(tmp_path)
    out = tmp_path / "lr"
    res = _run("export", "--format", "lerobot", "--out", str(out), "--repo", str(repo.root))
    assert res.exit_code == 0, res.output
    assert json.loads((out / "meta/info.json").read_text())["total_frames"] == 20
    res = _run("export", "--format", "robomimic", "--out", str(tmp_path / "rm.hdf5"), "--repo", str(repo.root))
    assert res.exit_code == 0 and (tmp_path / "rm.hdf5").exists()
    res = _run("import", str(tmp_path / "missing"), "--repo", str(tmp_path / "new"))
    assert res.exit_code == 1 and "no .h5 files" in res.output and "does not exist" in res.output


def test_reindex_rebuilds_a_deleted_catalog(tmp_path):
    """Issue 19 item 3: ``data check --reindex`` exited 2 with an API hint ("pass create=True")."""
    repo, ids = _repo(tmp_path)
    root = repo.root
    repo.close()
    for p in root.glob("catalog.sqlite*"):
        p.unlink()
    res = _run("check", "--repo", str(root))
    assert res.exit_code == 2 and "create=True" not in res.output
    assert "teleskill data check --reindex" in res.output
    res = _run("check", "--repo", str(root), "--reindex")
    assert res.exit_code == 0, res.output
    assert "rebuilding it from the episode files" in res.output
    with Repository(root, create=False) as again:
        assert [r.id for r in again.episodes()] == ids


def test_problem_count_matches_the_lines_listed(tmp_path):
    """Issue 19 item 9: after --reindex the summary said "1 problem(s)" under five listed problems."""
    repo, ids = _repo(tmp_path, n_eps=4)
    root = str(repo.root)
    for i in ids[:3]:  # three files gone: three catalogued-but-missing problems, all fixed by reindex
        repo.path_of(i).unlink()
    with open(repo.path_of(ids[3]), "r+b") as f:  # one truncated: unreadable, not fixable
        f.truncate(1000)
    res = _run("check", "--repo", root)
    listed = [ln for ln in res.output.splitlines() if ln.startswith(("missing", "size", "unreadable", "checksum"))]
    assert res.exit_code == 1 and f"{len(listed)} problem(s)" in res.output
    res = _run("check", "--repo", root, "--reindex")
    found = [ln for ln in res.output.splitlines() if ln.startswith(("missing", "size", "unreadable", "checksum"))]
    still = [ln for ln in res.output.splitlines() if ln.startswith("still: ")]
    assert res.exit_code == 1
    assert f"{len(found)} problem(s) found before --reindex, {len(still)} left" in res.output, res.output

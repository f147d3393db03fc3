"""Every numeric field of every config tree a CLI verb builds, and of every other config dataclass of the
package (teleop step, executor, session, takeover, planner, recorder, devices, gym env, ...), has a declared
range, and a hostile value set through the loader (``--set``) is either a valid config or a one-line
ConfigError, never a traceback.

The sweep validates through :func:`teleskill.config.load_config` (what the verbs call); a handful of real
CLI invocations (issue 19 item 4) check that the verbs stop with that one line before doing any work.
"""

import ast
import dataclasses
import importlib
import json
import math
import typing
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import teleskill
from teleskill import jsonio
from teleskill.autonomy.config import RunConfig, SapConfig
from teleskill.cli import app
from teleskill.config import Config, ConfigError, field_range, load_config
from teleskill.demo import DemoConfig
from teleskill.evaluation.experiments import PaperExperimentConfig
from teleskill.evaluation.harness import EvalConfig
from teleskill.operator.collect import CollectConfig
from teleskill.skills.config import TrainConfig
from teleskill.workcell_config import WorkcellConfig

#: the config trees behind --config/--set of train, collect, eval, run, sap, demo, experiment paper, teleop/doctor
TREES = (TrainConfig, CollectConfig, EvalConfig, RunConfig, SapConfig, DemoConfig, PaperExperimentConfig,
         WorkcellConfig)
#: config dataclasses not validated yet, each with the work that adds them (keep this empty)
KNOWN_UNCHECKED: dict[str, str] = {}


def config_classes_in_source():
    """``module.Class`` of every dataclass of the package that is a config: named ``*Config`` or deriving
    from ``Config`` (found in the source, so a new one cannot be left out of the sweep)."""
    root = Path(teleskill.__file__).parent
    out = []
    for path in sorted(root.rglob("*.py")):
        module = ".".join(("teleskill", *path.relative_to(root).with_suffix("").parts))
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef) and any("dataclass" in ast.unparse(d) for d in node.decorator_list):
                if node.name.endswith("Config") or any(ast.unparse(b) == "Config" for b in node.bases):
                    out.append(f"{module}.{node.name}")
    return out


def _buildable(cls):
    try:
        cls()
    except ConfigError:  # a required setting (e.g. a repository path) has no default
        return False
    return True


_FOUND = [getattr(importlib.import_module(name.rsplit(".", 1)[0]), name.rsplit(".", 1)[1])
          for name in config_classes_in_source() if name not in KNOWN_UNCHECKED]
#: every other config dataclass of the package: teleop step, executor, session, takeover, planner, recorder,
#: devices, gym env, console feeder, ... (their sub-configs are found by ``classes``)
OTHERS = tuple(c for c in _FOUND if _buildable(c))
#: configs whose defaults alone are refused (a required setting): their fields' ranges are checked, not swept
NEED_VALUES = tuple(c for c in _FOUND if not _buildable(c))
HOSTILE = (math.nan, math.inf, -math.inf, -1, 0, 1e300, 10**18)


def _is_number(v):
    return isinstance(v, int | float) and not isinstance(v, bool)


def _numeric_leaves(v):
    """True when ``v`` is a number or a (nested) container whose leaves include a number."""
    if _is_number(v):
        return True
    if isinstance(v, list | tuple):
        return any(_numeric_leaves(x) for x in v)
    if isinstance(v, dict):
        return any(_numeric_leaves(x) for x in v.values())
    return False


def classes(cls):
    """``cls`` and every config dataclass nested in it (each once)."""
    out = [cls]
    for f in dataclasses.fields(cls()):
        v = getattr(cls(), f.name)
        if dataclasses.is_dataclass(v):
            out += [c for c in classes(type(v)) if c not in out]
    return out


CLASSES = list(dict.fromkeys(c for t in TREES + OTHERS for c in classes(t)))


def _sample(cls, name, default):
    """``default``, or for a None default an example of the field's container type (``(0.0, 0.0)`` for a
    ``tuple[float, float] | None``), so the sweep puts hostile numbers where the numbers go."""
    if default is not None:
        return default
    for arg in typing.get_args(typing.get_type_hints(cls)[name]):
        if typing.get_origin(arg) in (tuple, list):
            return tuple(0.0 for _ in typing.get_args(arg))
    return default


def numeric_fields(cls):
    """(name, field, default value) of every numeric field of config dataclass ``cls`` (not of its sub-configs)."""
    inst = cls()
    for f in dataclasses.fields(inst):
        v = getattr(inst, f.name)
        if not dataclasses.is_dataclass(v) and (_numeric_leaves(v) or field_range(f) is not None):
            yield f.name, f, _sample(cls, f.name, v)


def _like(default, x):
    """A TOML literal of ``x`` shaped like ``default`` (a number, or the same container with ``x`` everywhere)."""
    def lit(y):
        if isinstance(y, float) and math.isnan(y):
            return "nan"
        if isinstance(y, float) and math.isinf(y):
            return "inf" if y > 0 else "-inf"
        return repr(y)

    if isinstance(default, list | tuple):
        return "[" + ", ".join(_like(d, x) for d in (default or [0.0])) + "]"
    if isinstance(default, dict):
        return "{" + ", ".join(f"{k} = {_like(d, x)}" for k, d in (default or {"a": 0.0}).items()) + "}"
    return lit(x)


ALL = [(cls, name, f, d) for cls in CLASSES for name, f, d in numeric_fields(cls)]


def _check(cls, name, f, default, x):
    try:
        cfg = load_config(cls, None, [f"{name}={_like(default, x)}"])
    except ConfigError as e:
        msg = str(e)
        assert "\n" not in msg and name.split("_")[0] in msg, msg  # one line that names the field
        return
    value = cfg
    for p in name.split("."):
        value = getattr(value, p)
    rng = field_range(f)
    leaves = value if isinstance(value, list | tuple) else list(value.values()) if isinstance(value, dict) else [value]
    for leaf in leaves:
        flat = leaf if isinstance(leaf, list | tuple) else [leaf]
        for y in flat:
            assert rng.ok(float(y)), f"{name} = {value!r} accepted outside {rng}"


def _field_default(f):
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def test_every_numeric_field_of_every_tree_declares_a_range():
    missing = [f"{cls.__name__}.{name}" for cls, name, f, _ in ALL if field_range(f) is None]
    missing += [f"{cls.__name__}.{f.name}" for cls in NEED_VALUES for f in dataclasses.fields(cls)
                if _numeric_leaves(_field_default(f)) and field_range(f) is None]
    assert not missing, f"numeric config fields without num(..., ge/gt/le/lt): {missing}"


def test_every_config_in_the_trees_is_validated_on_construction():
    plain = sorted(c.__name__ for c in CLASSES if not issubclass(c, Config))
    assert not plain, f"config dataclasses that do not derive from teleskill.config.Config: {plain}"


def test_the_source_scan_finds_the_configs_outside_the_cli_trees():
    names = {c.__name__ for c in OTHERS}
    assert {"TeleopConfig", "ExecutorConfig", "SessionConfig", "TakeoverConfig", "PlannerConfig", "EnvConfig",
            "RecorderConfig", "ViveConfig", "KeyboardConfig", "FeederConfig", "HandConfig"} <= names, names


@pytest.mark.parametrize("x", HOSTILE, ids=repr)
def test_hostile_values_give_a_valid_config_or_one_line(x):
    for cls, name, f, default in ALL:
        _check(cls, name, f, default, x)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(ALL), st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers()))
def test_random_values_give_a_valid_config_or_one_line(field, x):
    _check(*field, x)


runner = CliRunner()


def one_line_error(res, code):
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1, res.output


@pytest.mark.parametrize("override, field", [
    ("lr=nan", "lr = nan"), ("lr=-1", "lr = -1.0"), ("batch_size=0", "batch_size = 0"),
    ("model.prior_dropout=1.5", "model.prior_dropout = 1.5"), ("num_workers=-1", "num_workers = -1"),
])
def test_train_refuses_out_of_range_numbers_in_one_line(tmp_path, override, field):
    res = runner.invoke(app, ["train", "--repo", str(tmp_path / "repo"), "--out", str(tmp_path / "o"), "--set", override])
    one_line_error(res, 2)
    assert field in res.output and "must be" in res.output


@pytest.mark.parametrize("args, field", [
    (["--episodes", "-3"], "episodes = -3"), (["--workers", "0"], "workers = 0"),
    (["--max-episode-s", "nan"], "max_episode_s = nan"), (["--max-episode-s", "-1"], "max_episode_s = -1.0"),
    (["--image-size", "0"], "image_size = 0"),
])
def test_collect_refuses_out_of_range_options_in_one_line(tmp_path, args, field):
    res = runner.invoke(app, ["collect", "--repo", str(tmp_path / "repo"), *args])
    one_line_error(res, 1)
    assert field in res.output
    assert not (tmp_path / "repo").exists()  # refused before anything was created


@pytest.mark.parametrize("value", ["nan", "-5"])
def test_eval_refuses_a_bad_time_cap_in_one_line(tmp_path, value):
    res = runner.invoke(app, ["eval", "--policy", str(tmp_path), "--out", str(tmp_path / "o"),
                              "--set", f"max_duration_s={value}"])
    one_line_error(res, 1)
    assert "max_duration_s = " in res.output and "must be" in res.output


def test_json_output_never_holds_nan_or_infinity():
    text = jsonio.dumps({"slowdown": math.nan, "rate": [math.inf, 0.5], "ok": 1})
    assert json.loads(text) == {"slowdown": None, "rate": [None, 0.5], "ok": 1}
    assert "NaN" not in text and "Infinity" not in text


def test_demo_toml_with_negative_counts_or_nan_is_refused(tmp_path):
    for body, field in (("eval_trials = -2\n", "eval_trials = -2"), ("trial_max_s = nan\n", "trial_max_s = nan"),
                        ("demos_per_task = {pick_place = -5}\n", "demos_per_task.pick_place = -5")):
        p = tmp_path / "bad.toml"
        p.write_text(body)
        res = runner.invoke(app, ["demo", "--config", str(p), "--out", str(tmp_path / "run")])
        one_line_error(res, 2)
        assert field in res.output


def test_eval_takes_a_config_file_and_its_options_win(tmp_path):
    """``eval --config``: the file's fields apply (policy, task) and are range-checked; an option beats the file."""
    f = tmp_path / "eval.toml"
    f.write_text(f'policy = "{tmp_path / "from_file"}"\ntrials = 3\n')
    res = runner.invoke(app, ["eval", "--config", str(f), "--out", str(tmp_path / "o")])
    one_line_error(res, 1)
    assert "from_file does not exist" in res.output
    res = runner.invoke(app, ["eval", "--config", str(f), "--policy", str(tmp_path / "from_option"), "--out", str(tmp_path / "o")])
    one_line_error(res, 1)
    assert "from_option does not exist" in res.output
    f.write_text('task = "pick_place"\nmax_duration_s = -5.0\n')
    res = runner.invoke(app, ["eval", "--config", str(f), "--policy", str(tmp_path), "--out", str(tmp_path / "o")])
    one_line_error(res, 1)
    assert "max_duration_s = -5.0: must be" in res.output


def test_a_range_error_survives_the_trip_from_a_worker_process():
    """A worker process hands its errors to the parent by pickle; a FieldError that could not be rebuilt there
    broke the whole process pool ("worker process died") instead of naming the field."""
    import pickle

    from teleskill.config import FieldError
    from teleskill.inference.config import InferenceConfig

    with pytest.raises(FieldError) as info:
        InferenceConfig(k=0)
    back = pickle.loads(pickle.dumps(info.value))
    assert isinstance(back, FieldError) and str(back) == str(info.value)
    assert (back.path, back.value, back.rule) == (info.value.path, info.value.value, info.value.rule)


def test_a_calibrated_eps_of_any_finite_size_is_accepted():
    """det_std is a product of nz standard deviations: a prior that dropout barely moves calibrates to eps ~ 1e19."""
    from teleskill.inference.config import InferenceConfig

    assert InferenceConfig(eps=7.1e18).eps == 7.1e18
    with pytest.raises(ConfigError):
        InferenceConfig(eps=float("inf"))

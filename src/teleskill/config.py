"""Typed dataclass configuration: defaults in code, a TOML file on top, dotted CLI overrides last.

Example::

    @dataclass
    class TrainConfig:
        lr: float = 3e-4
        batch_size: int = 64

    cfg = load_config(TrainConfig, path="train.toml", overrides=["lr=1e-3"])

Nested dataclasses are addressed with dots (``model.nz=12``). Unknown keys are an error that lists
the valid ones, never silently ignored. Values in overrides are parsed as TOML literals when they
can be (``1e-3``, ``true``, ``[1, 2]``, ``"text"``) and taken as plain strings otherwise.

Validation, one mechanism for every config: a config dataclass derives from :class:`Config`, whose
``__post_init__`` checks every field's declared range (:func:`num`: finite, sign, bounds; applied to each
number inside a list, tuple or dict) and then the class's own cross-field rules (:meth:`Config.check`).
Any float field is refused when NaN or infinite unless its range allows infinity. A bad value is a
one-line :class:`ConfigError` naming the dotted field and the valid range, e.g.
``model.prior_dropout = 1.5: must be a number in [0, 1)``. Construction in code, a TOML file and
``--set`` all go through it.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from teleskill.errors import ConfigError

T = TypeVar("T")


class FieldError(ConfigError):
    """A field's value is outside its declared range; ``path`` is the dotted field name."""

    def __init__(self, path: str, value: Any, rule: str) -> None:
        self.path, self.value, self.rule = path, value, rule
        super().__init__(f"{path} = {value!r}: must be {rule}")

    def __reduce__(self) -> tuple:
        # pickled by its fields (a worker process hands its errors to the parent; the default would call
        # __init__ with the message alone and fail there, which breaks the whole process pool)
        return (FieldError, (self.path, self.value, self.rule))

    def under(self, where: str) -> FieldError:
        """The same error with ``where.`` in front of the field name."""
        return FieldError(f"{where}.{self.path}", self.value, self.rule)


@dataclasses.dataclass(frozen=True)
class Range:
    """The valid values of a numeric field: bounds (``ge``/``gt``/``le``/``lt``) and finiteness."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    allow_inf: bool = False

    def ok(self, x: float) -> bool:
        if math.isnan(x) or (math.isinf(x) and not self.allow_inf):
            return False
        return not ((self.ge is not None and not x >= self.ge) or (self.gt is not None and not x > self.gt)
                    or (self.le is not None and not x <= self.le) or (self.lt is not None and not x < self.lt))

    def describe(self, integer: bool) -> str:
        def fmt(x: float) -> str:
            return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"

        kind = "an integer" if integer else ("a number" if self.allow_inf else "a finite number")
        lo = f"[{fmt(self.ge)}" if self.ge is not None else (f"({fmt(self.gt)}" if self.gt is not None else None)
        hi = f"{fmt(self.le)}]" if self.le is not None else (f"{fmt(self.lt)})" if self.lt is not None else None)
        if lo and hi:
            return f"{kind} in {lo}, {hi}"
        if lo:
            return f"{kind} {'>=' if lo[0] == '[' else '>'} {lo[1:]}"
        if hi:
            return f"{kind} {'<=' if hi[-1] == ']' else '<'} {hi[:-1]}"
        return kind


def num(default: Any, *, ge: float | None = None, gt: float | None = None, le: float | None = None,
        lt: float | None = None, allow_inf: bool = False) -> Any:
    """A dataclass field holding numbers, with its valid range (checked by :class:`Config`).

    ``default`` may be a number or a list/tuple/dict of numbers (each is checked); mutable defaults are
    copied per instance. Example: ``lr: float = num(3e-4, gt=0)``, ``record_size: tuple[int, int] =
    num((96, 96), ge=1, le=4096)``.
    """
    meta = {"range": Range(ge, gt, le, lt, allow_inf)}
    if isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def check_pair(name: str, pair: tuple[float, ...] | list[float]) -> None:
    """Raise :class:`ConfigError` unless ``pair`` is ``[lo, hi]`` with ``lo <= hi`` (a range-valued field)."""
    if len(pair) != 2 or not pair[0] <= pair[1]:
        raise ConfigError(f"{name} = {list(pair)}: must be [lo, hi] with lo <= hi")


def field_range(f: dataclasses.Field) -> Range | None:
    """The declared :class:`Range` of a dataclass field, or None."""
    return f.metadata.get("range")


def _check_numbers(path: str, value: Any, rng: Range | None) -> None:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return
    if isinstance(value, int | float):
        rule = rng or Range()
        if isinstance(value, float) or rng is not None:
            if not rule.ok(float(value)):
                raise FieldError(path, value, rule.describe(isinstance(value, int)))
        return
    if isinstance(value, list | tuple):
        try:
            for v in value:
                _check_numbers(path, v, rng)
        except FieldError as e:
            raise FieldError(path, value, f"{e.rule} (each item)") from None
    elif isinstance(value, dict):
        for k, v in value.items():
            _check_numbers(f"{path}.{k}", v, rng)


@functools.cache
def _choices(cls: type) -> dict[str, tuple]:
    """``{field: allowed values}`` of the ``Literal`` fields of dataclass ``cls``."""
    try:
        hints = typing.get_type_hints(cls)
    except (NameError, TypeError):  # an annotation only importable under TYPE_CHECKING: no Literal check
        return {}
    return {f.name: typing.get_args(hints[f.name]) for f in dataclasses.fields(cls)
            if typing.get_origin(hints.get(f.name)) is typing.Literal}


class Config:
    """Base class of teleskill's config dataclasses: validated on construction (see the module docstring)."""

    def __post_init__(self) -> None:
        choices = _choices(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if f.name in choices and value not in choices[f.name]:
                raise FieldError(f.name, value, "one of " + ", ".join(map(repr, choices[f.name])))
            if not (dataclasses.is_dataclass(value) and not isinstance(value, type)):  # sub-configs check themselves
                _check_numbers(f.name, value, field_range(f))
        self.check()

    def check(self) -> None:
        """Cross-field rules of this config; raise :class:`ConfigError` (override where needed)."""


def _parse_literal(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if _is_dataclass_type(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        for a in args:
            try:
                return _coerce(value, a, where)
            except (ConfigError, TypeError, ValueError):
                continue
        raise ConfigError(f"{where}: {value!r} does not fit {tp}")
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where}: {value!r} is not one of {typing.get_args(tp)}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            return tuple(_coerce(v, a, where) for v, a in zip(value, args, strict=True))
        inner = args[0] if args else Any
        seq = [_coerce(v, inner, where) for v in value]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, e.g. {{pick_place = 80}} (TOML inline table), got {value!r}")
        args = typing.get_args(tp)
        if len(args) == 2:
            return {_coerce(k, args[0], where): _coerce(v, args[1], f"{where}.{k}") for k, v in value.items()}
        return dict(value)
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is str:
        return str(value)
    if tp is Path:
        return Path(value)
    return value


def from_dict(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from a (nested) dict, checking names and types."""
    types_ = _field_types(cls)
    unknown = set(data) - set(types_)
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown key(s) {sorted(unknown)}; valid keys: {sorted(types_)}"
        )
    base = cls()  # type: ignore[call-arg]
    kwargs = {}
    for k, v in data.items():
        sub = f"{where}.{k}" if where else k
        if _is_dataclass_type(types_[k]) and isinstance(v, dict):
            # merge partial tables onto the default sub-config
            kwargs[k] = from_dict(types_[k], {**to_dict(getattr(base, k)), **v}, sub)
        else:
            kwargs[k] = _coerce(v, types_[k], sub)
    try:
        return dataclasses.replace(base, **kwargs)
    except FieldError as e:
        raise (e.under(where) if where else e) from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, JSON/TOML-friendly dict of a dataclass config (tuples become lists, Paths strings)."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, list | tuple):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, Path):
            return str(v)
        return v

    return conv(cfg)


def _set(data: dict[str, Any], key: str, value: Any, what: str) -> None:
    """Set dotted ``key`` of the nested dict ``data`` (a known key only; ``what`` names it in errors)."""
    parts = key.strip().split(".")
    node = data
    for p in parts[:-1]:
        if p not in node or not isinstance(node[p], dict):
            raise ConfigError(f"{what}: {p!r} is not a config section; valid: {sorted(node)}")
        node = node[p]
    if parts[-1] not in node:
        raise ConfigError(f"{what}: unknown key {parts[-1]!r}; valid: {sorted(node)}")
    node[parts[-1]] = value


def _read_file(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"config file {p} does not exist")
    try:
        text = p.read_text()
        return json.loads(text) if p.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"config file {p} is not valid {'JSON' if p.suffix == '.json' else 'TOML'}: {e}") from e


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``, table by table (a partial table keeps the other keys of ``base``)."""
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def apply_overrides(cfg: T, overrides: list[str] | tuple[str, ...]) -> T:
    """Return a copy of ``cfg`` with ``key.sub=value`` overrides applied."""
    data = to_dict(cfg)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form key=value (e.g. train.lr=1e-3)")
        key, text = item.split("=", 1)
        _set(data, key, _parse_literal(text.strip()), f"override {item!r}")
    return from_dict(type(cfg), data)


def load_config(cls: type[T] | T, path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = (),
                values: dict[str, Any] | None = None, sections: dict[str, str | Path | None] | None = None) -> T:
    """The one way a CLI verb builds its config tree; later steps win:

    1. ``cls``'s defaults (or the config instance ``cls``, e.g. a preset);
    2. the TOML (or JSON) file at ``path`` (the verb's ``--config``; a partial file keeps the other defaults);
    3. ``sections``: dotted key -> file of that sub-config (e.g. ``{"workcell": path}`` for ``--workcell``);
    4. ``values``: dotted key -> value of the verb's own options (None = option not given);
    5. ``overrides``: ``--set key=value`` strings.

    The result is validated (:class:`Config`). Raises :class:`ConfigError` naming the bad key or field.
    """
    base = cls if not isinstance(cls, type) else cls()  # type: ignore[call-arg]
    data = to_dict(base)
    if path is not None:
        data = _merge(data, _read_file(path))
    for key, sub_path in (sections or {}).items():
        if sub_path is not None:
            node = data
            for p in key.split("."):
                node = node[p]
            node.update(_merge(node, _read_file(sub_path)))
    for key, value in (values or {}).items():
        if value is not None:
            _set(data, key, to_dict(value) if dataclasses.is_dataclass(value) else value, f"option {key}")
    return apply_overrides(from_dict(type(base), data), list(overrides))


def dump_toml(cfg: Any) -> str:
    """Serialise a config to TOML text (simple writer: scalars, lists, nested tables)."""

    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        if v is None:
            raise ConfigError("TOML has no null; use a default instead of None")
        raise ConfigError(f"cannot write {v!r} to TOML")

    lines: list[str] = []

    def table(d: dict[str, Any], prefix: str) -> None:
        subs = {k: v for k, v in d.items() if isinstance(v, dict)}
        for k, v in d.items():
            if not isinstance(v, dict) and v is not None:
                lines.append(f"{k} = {scalar(v)}")
        for k, v in subs.items():
            name = f"{prefix}.{k}" if prefix else k
            lines.append("")
            lines.append(f"[{name}]")
            table(v, name)

    table(to_dict(cfg), "")
    return "\n".join(lines).strip() + "\n"

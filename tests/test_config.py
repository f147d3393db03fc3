from dataclasses import dataclass, field

import pytest

from teleskill.config import ConfigError, apply_overrides, dump_toml, load_config


@dataclass
class Inner:
    nz: int = 12
    lr: float = 3e-4


@dataclass
class Outer:
    name: str = "x"
    flag: bool = False
    inner: Inner = field(default_factory=Inner)
    sizes: tuple[int, ...] = (1, 2)
    counts: dict[str, int] = field(default_factory=lambda: {"a": 1})


def test_overrides_nested_and_typed():
    cfg = apply_overrides(Outer(), ["inner.nz=8", "flag=true", "name=abc", "sizes=[3, 4, 5]"])
    assert cfg.inner.nz == 8 and cfg.flag is True and cfg.name == "abc" and cfg.sizes == (3, 4, 5)


def test_dict_override_is_a_toml_table_with_typed_values():
    cfg = apply_overrides(Outer(), ["counts={pick_place = 200, pouring = 20}"])
    assert cfg.counts == {"pick_place": 200, "pouring": 20}
    with pytest.raises(ConfigError, match="inline table"):
        apply_overrides(Outer(), ['counts={"pick_place": 200}'])  # JSON, not TOML: a clear error, no traceback
    with pytest.raises(ConfigError):
        apply_overrides(Outer(), ["counts={a = 'many'}"])


def test_unknown_key_lists_valid(tmp_path):
    with pytest.raises(ConfigError, match="valid"):
        apply_overrides(Outer(), ["inner.bogus=1"])


def test_type_error():
    with pytest.raises(ConfigError):
        apply_overrides(Outer(), ["inner.nz=abc"])


def test_toml_roundtrip(tmp_path):
    cfg = apply_overrides(Outer(), ["inner.lr=0.01"])
    p = tmp_path / "c.toml"
    p.write_text(dump_toml(cfg))
    back = load_config(Outer, p)
    assert back == cfg
    partial = tmp_path / "p.toml"
    partial.write_text("[inner]\nnz = 5\n")
    assert load_config(Outer, partial).inner == Inner(nz=5)

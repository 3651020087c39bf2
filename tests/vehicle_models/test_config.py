from dataclasses import dataclass

import pytest

from vehicle_models.config import ConfigError, dataclass_from_mapping, dataclass_to_mapping, load_toml
from vehicle_models.scene import LaneNumbering


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0


@dataclass(frozen=True)
class Outer:
    name: str
    pair: tuple[float, int] = (1.0, 2)
    values: tuple[float, ...] = ()
    numbering: LaneNumbering = LaneNumbering.INTERNAL
    inner: Inner = Inner()
    flag: bool = False

    def __post_init__(self):
        if self.pair[0] < 0:
            raise ValueError("Outer.pair[0] must be ≥ 0")


def test_round_trip_and_types():
    cfg = dataclass_from_mapping(
        Outer,
        {
            "name": "a",
            "pair": [2.5, 3],
            "values": [1, 2.0],
            "numbering": "left_is_one",
            "inner": {"gain": 2},
            "flag": True,
        },
        "test.toml",
    )
    assert cfg.pair == (2.5, 3) and isinstance(cfg.pair[1], int)
    assert cfg.values == (1.0, 2.0) and cfg.numbering is LaneNumbering.LEFT_IS_ONE
    assert cfg.inner.gain == 2.0
    assert dataclass_from_mapping(Outer, dataclass_to_mapping(cfg)) == cfg


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"name": "a", "typo": 1}, r"unknown key\(s\) 'typo'"),
        ({}, r"missing required key\(s\) 'name'"),
        ({"name": 3}, "name: expected a string"),
        ({"name": "a", "pair": [1.0]}, "expected 2 values"),
        ({"name": "a", "pair": [1.0, 2.5]}, r"pair\[1\]: expected an integer"),
        ({"name": "a", "flag": 1}, "expected true or false"),
        ({"name": "a", "numbering": "sideways"}, "'sideways' is not one of"),
        ({"name": "a", "inner": {"gain": "x"}}, "gain: expected a number"),
        ({"name": "a", "pair": [-1.0, 2]}, r"pair\[0\] must be ≥ 0"),
    ],
)
def test_errors_name_source_and_key(data, match):
    with pytest.raises(ConfigError, match=match) as info:
        dataclass_from_mapping(Outer, data, "cfg.toml")
    assert str(info.value).startswith("cfg.toml")


def test_load_toml_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("x = [1,\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_toml(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_toml(tmp_path / "missing.toml")
    big = tmp_path / "big.toml"
    big.write_text("a = 1\n" * 100)
    with pytest.raises(ConfigError, match="larger than the 10-byte limit"):
        load_toml(big, max_bytes=10)

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from pernn.config import flatten, from_dict, load_section, to_dict
from pernn.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    hidden: tuple[int, ...]
    act: Literal["relu", "leaky_relu"] = "relu"


@dataclass(frozen=True)
class Outer:
    lr: float
    inner: Inner
    tags: dict[str, str] = field(default_factory=dict)
    out: Path | None = None


def test_from_dict_builds_nested_frozen_dataclasses():
    cfg = from_dict(Outer, {"lr": 1, "inner": {"hidden": [8, 4]}, "out": "x/y"})
    assert cfg.lr == 1.0 and isinstance(cfg.lr, float)
    assert cfg.inner == Inner(hidden=(8, 4), act="relu")
    assert cfg.out == Path("x/y")
    assert to_dict(cfg) == {
        "lr": 1.0,
        "inner": {"hidden": [8, 4], "act": "relu"},
        "tags": {},
        "out": Path("x/y"),
    }


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"lr": 1e-3, "inner": {"hidden": [8]}, "typo": 1}, r"unknown key\(s\) \['typo'\]"),
        ({"inner": {"hidden": [8]}}, "missing required key 'lr'"),
        ({"lr": "fast", "inner": {"hidden": [8]}}, r"sec\.lr: expected a number"),
        ({"lr": 1e-3, "inner": {"hidden": [8], "act": "tanh"}}, r"sec\.inner\.act: 'tanh'"),
        ({"lr": 1e-3, "inner": {"hidden": ["a"]}}, r"sec\.inner\.hidden\[0\]"),
        ({"lr": True, "inner": {"hidden": [8]}}, "expected a number, got True"),
    ],
)
def test_from_dict_rejects_bad_config_naming_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(Outer, data, where="sec")


def test_load_section_reads_dotted_section(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text("a:\n  b:\n    lr: 0.5\n    inner: {hidden: [2]}\n")
    assert load_section("a.b", Outer, p).lr == 0.5
    with pytest.raises(ConfigError, match="missing section 'a.c'"):
        load_section("a.c", Outer, p)


def test_flatten():
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": None}) == {
        "a.b": 1,
        "a.c.d": [1, 2],
        "e": None,
    }


def test_expand_variants_resolves_chains_and_rejects_bad_keys():
    from pernn.config import expand_variants

    entries = {
        "pernn": {"net": {"encoder": {"layer": "skip"}, "residual": {"hidden": [8]}}},
        "penn": {"base": "pernn", "set": {"net.residual": None}},
        "penn_noskip": {"base": "penn", "set": {"net.encoder.layer": "plain"}},
    }
    out = expand_variants(entries)
    assert out["penn_noskip"] == {"net": {"encoder": {"layer": "plain"}, "residual": None}}
    assert out["pernn"]["net"]["residual"] == {"hidden": [8]}  # the base is not modified
    with pytest.raises(ConfigError, match="does not exist in base"):
        expand_variants({"a": {"x": 1}, "b": {"base": "a", "set": {"y.z": 1}}})
    with pytest.raises(ConfigError, match="circular"):
        expand_variants({"a": {"base": "b"}, "b": {"base": "a"}})
    with pytest.raises(ConfigError, match="unknown 'c'"):
        expand_variants({"a": {"base": "c"}})


def test_a_profile_is_a_file_of_checked_overrides_and_params_say_what_runs(tmp_path, monkeypatch):
    from pernn.config import apply_profile, load_params, load_profile, profile_args

    p = tmp_path / "params.yaml"
    p.write_text("train: {seeds: [9], lr: 0.1, cap: 3}\n")
    monkeypatch.setenv("PERNN_PARAMS", str(p))
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "paper.yaml").write_text("train.seeds: [0, 1]\ntrain.cap: null\n")
    params = load_params(p)
    assert params["train"] == {"seeds": [9], "lr": 0.1, "cap": 3}  # nothing overlaid
    overrides = load_profile("paper", params)
    assert apply_profile(params, overrides)["train"] == {"seeds": [0, 1], "lr": 0.1, "cap": None}
    assert profile_args(overrides) == ["-S", "train.seeds=[0, 1]", "-S", "train.cap=null"]
    with pytest.raises(ConfigError, match="no profile 'fast'"):
        load_profile("fast", params)
    (tmp_path / "profiles" / "typo.yaml").write_text("train.sedes: [1]\n")
    with pytest.raises(ConfigError, match="'train.sedes' names no existing key"):
        load_profile("typo", params)
    p.write_text("profile: quick\nprofiles: {quick: {}}\ntrain: {}\n")  # the old overlay
    with pytest.raises(ConfigError, match="'profile'/'profiles' are gone"):
        load_params(p)


def test_the_repository_profiles_name_existing_keys():
    from pernn.config import PROJECT_ROOT, load_params, load_profile

    params = load_params(PROJECT_ROOT / "params.yaml")
    for path in sorted((PROJECT_ROOT / "profiles").glob("*.yaml")):
        assert load_profile(path.stem, params)

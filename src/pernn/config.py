"""params.yaml is the only configuration; this module reads it into typed, frozen dataclasses.

Each subpackage declares the dataclasses for its own sections (``pernn.flux.config`` for the flux
stages, ...) and builds them with :func:`load_section`, so a typo in params.yaml is an error that
names the key, not a silent default.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

from pernn.errors import ConfigError

PROJECT_ROOT = Path(__file__).resolve().parents[2]
"""Repository root (the folder with params.yaml and dvc.yaml) for an editable install."""

T = TypeVar("T")


def params_path() -> Path:
    """The params file: ``$PERNN_PARAMS`` if set, else ``params.yaml`` in the working directory
    (DVC runs stages from the repository root), else the one at the repository root."""
    env = os.environ.get("PERNN_PARAMS")
    if env:
        return Path(env)
    local = Path("params.yaml")
    return local if local.exists() else PROJECT_ROOT / "params.yaml"


def load_params(path: Path | None = None) -> dict[str, Any]:
    """The whole params file as a dict: exactly the values the stages run with."""
    path = path or params_path()
    data = _read_yaml(path, "params file")
    if "profiles" in data or "profile" in data:
        raise ConfigError(
            f"{path}: 'profile'/'profiles' are gone: params.yaml holds the values that run; "
            "a profile is a file of overrides in profiles/ (see `pernn config profile`)"
        )
    return data


def _read_yaml(path: Path, what: str) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


PROFILES_DIR = Path("profiles")


def profile_path(name: str) -> Path:
    """``profiles/<name>.yaml`` next to the params file."""
    return params_path().resolve().parent / PROFILES_DIR / f"{name}.yaml"


def load_profile(name: str, params: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A profile's dotted keys and values, each checked to name an existing key of params.yaml
    (a typo is an error, not a new key)."""
    path = profile_path(name)
    if not path.exists():
        have = sorted(p.stem for p in path.parent.glob("*.yaml"))
        raise ConfigError(f"{path}: no profile {name!r} (have {have})")
    overrides = _read_yaml(path, "profile")
    params = params if params is not None else load_params()
    for dotted in overrides:
        parent, _, last = str(dotted).rpartition(".")
        node = get_section(params, parent) if parent else params
        if not isinstance(node, Mapping) or last not in node:
            raise ConfigError(f"{path}: {dotted!r} names no existing key of params.yaml")
    return overrides


def apply_profile(params: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``params`` with a profile's dotted keys replaced (what the experiment will run).

    >>> apply_profile({"a": {"b": 1, "c": 3}}, {"a.b": 2})["a"]
    {'b': 2, 'c': 3}
    """
    out = copy.deepcopy(dict(params))
    for dotted, value in overrides.items():
        parent, _, last = str(dotted).rpartition(".")
        node = get_section(out, parent) if parent else out
        node[last] = copy.deepcopy(value)
    return out


def profile_args(overrides: Mapping[str, Any]) -> list[str]:
    """``dvc exp run`` arguments that set a profile's keys: ``-S key=<YAML value>``.

    >>> profile_args({"train.seeds": [0, 1], "train.cap": None})
    ['-S', 'train.seeds=[0, 1]', '-S', 'train.cap=null']
    """
    args: list[str] = []
    for dotted, value in overrides.items():
        text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
        text = text.removesuffix("\n...").strip()
        args += ["-S", f"{dotted}={text}"]
    return args


def get_section(params: Mapping[str, Any], name: str) -> Any:
    """A (dotted) section of an already loaded params mapping."""
    node: Any = params
    for part in name.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"params.yaml: missing section '{name}' (no key '{part}')")
        node = node[part]
    return node


def load_section(name: str, cls: type[T], path: Path | None = None) -> T:
    """Read section ``name`` (dotted for nested keys) of params.yaml into dataclass ``cls``."""
    return from_dict(cls, get_section(load_params(path), name), where=name)


def from_dict(cls: type[T], data: Any, where: str = "") -> T:
    """Build dataclass ``cls`` from plain data, strictly: unknown keys and wrong types are errors.

    Supports nested dataclasses, ``tuple[X, ...]``, ``dict[str, X]``, ``X | None``, ``Literal``
    and scalars (an int is accepted where a float is expected)."""
    value = _convert(cls, data, where or cls.__name__)
    return typing.cast(T, value)


def to_dict(obj: Any) -> Any:
    """Inverse of :func:`from_dict`: plain data (tuples become lists) for logging and YAML."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def flatten(data: Mapping[str, Any], prefix: str = "", sep: str = ".") -> dict[str, Any]:
    """Nested mapping -> flat ``{"a.b.c": value}`` (lists kept as values), e.g. MLflow params."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{sep}{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, name, sep))
        else:
            out[name] = value
    return out


def expand_variants(entries: Mapping[str, Any], where: str = "models") -> dict[str, Any]:
    """Resolve ablations written as configuration: an entry ``{base: other, set: {...}}`` is a
    deep copy of entry ``other`` (itself possibly a variant) with dotted keys replaced, e.g.
    ``{base: pernn, set: {net.residual: null, net.encoder.layer: plain}}``.

    >>> expand_variants({"a": {"x": {"y": 1, "z": 2}}, "b": {"base": "a", "set": {"x.y": 5}}})
    {'a': {'x': {'y': 1, 'z': 2}}, 'b': {'x': {'y': 5, 'z': 2}}}
    """
    resolved: dict[str, Any] = {}

    def resolve(name: str, chain: tuple[str, ...]) -> Any:
        if name in resolved:
            return resolved[name]
        if name not in entries:
            who = chain[-1] if chain else name
            raise ConfigError(f"params.yaml: {where}: {who!r} is based on unknown {name!r}")
        if name in chain:
            raise ConfigError(f"params.yaml: {where}: circular base chain {[*chain, name]}")
        entry = entries[name]
        if isinstance(entry, Mapping) and "base" in entry:
            extra = sorted(set(entry) - {"base", "set"})
            if extra:
                raise ConfigError(
                    f"params.yaml: {where}.{name}: a variant has only 'base' and 'set', "
                    f"got {extra}"
                )
            out = copy.deepcopy(resolve(str(entry["base"]), (*chain, name)))
            for dotted, value in (entry.get("set") or {}).items():
                node = out
                parts = str(dotted).split(".")
                for part in parts[:-1]:
                    if not isinstance(node.get(part), dict):
                        raise ConfigError(
                            f"params.yaml: {where}.{name}.set: {dotted!r} does not exist in "
                            f"base {entry['base']!r}"
                        )
                    node = node[part]
                node[parts[-1]] = copy.deepcopy(value)
        else:
            out = copy.deepcopy(entry)
        resolved[name] = out
        return out

    return {name: resolve(name, ()) for name in entries}


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"params.yaml: {where}: expected a mapping, got {value!r}")
        hints = get_type_hints(tp)
        fields = {f.name: f for f in dataclasses.fields(tp) if f.init}
        unknown = sorted(set(value) - set(fields))
        if unknown:
            raise ConfigError(
                f"params.yaml: {where}: unknown key(s) {unknown}; "
                f"expected some of {sorted(fields)}"
            )
        kwargs = {}
        for name, field in fields.items():
            if name in value:
                kwargs[name] = _convert(hints[name], value[name], f"{where}.{name}")
            elif (
                field.default is dataclasses.MISSING
                and field.default_factory is dataclasses.MISSING
            ):
                raise ConfigError(f"params.yaml: {where}: missing required key '{name}'")
        return tp(**kwargs)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"params.yaml: {where}: {value!r} matches none of {tp}: {errors}")
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ConfigError(f"params.yaml: {where}: {value!r} is not one of {list(allowed)}")
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"params.yaml: {where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"params.yaml: {where}: expected {len(args)} items, got {value!r}")
        return tuple(
            _convert(a, v, f"{where}[{i}]")
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin in (dict, Mapping):
        key_t, val_t = get_args(tp) or (Any, Any)
        if not isinstance(value, Mapping):
            raise ConfigError(f"params.yaml: {where}: expected a mapping, got {value!r}")
        return {
            _convert(key_t, k, f"{where} key"): _convert(val_t, v, f"{where}.{k}")
            for k, v in value.items()
        }
    if origin is list:
        (item_t,) = get_args(tp) or (Any,)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"params.yaml: {where}: expected a list, got {value!r}")
        return [_convert(item_t, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"params.yaml: {where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"params.yaml: {where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"params.yaml: {where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"params.yaml: {where}: expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str):
            raise ConfigError(f"params.yaml: {where}: expected a path string, got {value!r}")
        return Path(value)
    raise ConfigError(f"params.yaml: {where}: unsupported config type {_type_name(tp)}")

"""A search space resolved against one model's configuration tree.

Resolution checks every target exists (a typo is an error; a parameter marked ``optional``
is skipped for a model that lacks its target, e.g. the residual width for PENN), reads the
params.yaml value of each parameter (the default trial) and gives a stable description for
the study's identity.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pernn.config import to_dict
from pernn.errors import ConfigError
from pernn.overrides import get_path, has_path
from pernn.tune.config import ParamSpec

if TYPE_CHECKING:
    import optuna

log = logging.getLogger(__name__)


def layer_widths(width: int, depth: int, shrink: float = 1.0) -> list[int]:
    """Hidden widths of a ``layers`` parameter.

    >>> layer_widths(16, 2, 0.5), layer_widths(32, 3), layer_widths(8, 0)
    ([16, 8], [32, 32, 32], [])
    """
    return [max(1, round(width * shrink**i)) for i in range(depth)]


@dataclass(frozen=True)
class Param:
    name: str
    spec: ParamSpec
    default: Any  # the configuration's current value at the first target (None: unknown)

    def optuna_names(self) -> tuple[str, ...]:
        if self.spec.type == "layers":
            return (f"{self.name}.width", f"{self.name}.depth")
        return (self.name,)

    def value(self, values: Mapping[str, Any]) -> Any:
        """The tree value from Optuna's parameter values."""
        if self.spec.type == "layers":
            return layer_widths(
                int(values[f"{self.name}.width"]),
                int(values[f"{self.name}.depth"]),
                self.spec.shrink,
            )
        return values[self.name]

    def default_values(self) -> dict[str, Any]:
        """Optuna parameter values that reproduce the default, or {} if it is outside the
        space (that parameter is then sampled in the default trial)."""
        s, d = self.spec, self.default
        if s.type == "layers":
            assert s.width is not None and s.depth is not None
            if isinstance(d, list | tuple) and not d and s.depth[0] == 0:
                return {f"{self.name}.width": s.width[0], f"{self.name}.depth": 0}  # linear
            if not isinstance(d, list | tuple) or not d:
                return {}
            w, n = int(d[0]), len(d)
            if list(d) != layer_widths(w, n, s.shrink):
                return {}
            if s.width[0] <= w <= s.width[1] and s.depth[0] <= n <= s.depth[1]:
                return {f"{self.name}.width": w, f"{self.name}.depth": n}
            return {}
        if s.type == "categorical":
            return {self.name: d} if d in s.choices else {}
        if isinstance(d, bool) or not isinstance(d, int | float):
            return {}
        assert s.low is not None and s.high is not None
        if not s.low <= d <= s.high:
            return {}
        if s.type == "int":
            step = int(s.step or 1)
            return {self.name: int(d)} if (int(d) - int(s.low)) % step == 0 else {}
        if s.step is not None and not math.isclose((d - s.low) / s.step % 1.0, 0.0):
            return {}
        return {self.name: float(d)}

    def suggest(self, trial: optuna.Trial) -> Any:
        s = self.spec
        if s.type == "layers":
            assert s.width is not None and s.depth is not None
            w = trial.suggest_int(f"{self.name}.width", s.width[0], s.width[1], log=True)
            d = trial.suggest_int(f"{self.name}.depth", s.depth[0], s.depth[1])
            return layer_widths(w, d, s.shrink)
        if s.type == "categorical":
            return trial.suggest_categorical(self.name, list(s.choices))
        assert s.low is not None and s.high is not None
        if s.type == "int":
            return trial.suggest_int(
                self.name, int(s.low), int(s.high), step=int(s.step or 1), log=s.log
            )
        return trial.suggest_float(self.name, s.low, s.high, step=s.step, log=s.log)


@dataclass(frozen=True)
class Space:
    params: tuple[Param, ...]

    def __bool__(self) -> bool:
        return bool(self.params)

    def suggest(self, trial: optuna.Trial) -> dict[str, Any]:
        """Sample every parameter; return the overrides (dotted tree key -> value)."""
        return self._overrides({p.name: p.suggest(trial) for p in self.params})

    def overrides(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Overrides from a finished trial's Optuna parameter values."""
        return self._overrides({p.name: p.value(values) for p in self.params})

    def _overrides(self, by_param: Mapping[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for p in self.params:
            for target in p.spec.targets:
                out[target] = by_param[p.name]
        return out

    def default_values(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for p in self.params:
            out.update(p.default_values())
        return out

    def corner(self) -> dict[str, Any]:
        """Optuna values at the low end of every range (to check the configuration builds)."""
        out: dict[str, Any] = {}
        for p in self.params:
            s = p.spec
            if s.type == "layers":
                assert s.width is not None and s.depth is not None
                out[f"{p.name}.width"], out[f"{p.name}.depth"] = s.width[0], s.depth[0]
            elif s.type == "categorical":
                out[p.name] = s.choices[0]
            else:
                assert s.low is not None
                out[p.name] = int(s.low) if s.type == "int" else float(s.low)
        return out

    def describe(self) -> dict[str, Any]:
        return {p.name: to_dict(p.spec) for p in self.params}


def resolve_space(specs: Mapping[str, ParamSpec], tree: Mapping[str, Any], where: str) -> Space:
    """The parameters of ``specs`` that apply to ``tree``, with their current values."""
    params = []
    for name, spec in specs.items():
        missing = [t for t in spec.targets if not has_path(tree, t)]
        if missing:
            if spec.optional:
                log.info("%s: parameter %s does not apply (no %s)", where, name, missing)
                continue
            roots = sorted(tree)
            raise ConfigError(
                f"params.yaml: {where}.{name}: target(s) {missing} not in the model's "
                f"configuration (roots {roots}); fix the key or mark the parameter optional"
            )
        default = get_path(tree, spec.targets[0])
        params.append(Param(name, spec, to_dict(default)))
    return Space(tuple(params))

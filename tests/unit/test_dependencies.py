"""Dependencies run one way: core -> case studies -> tune -> cli (docs/framework.md).

Every ``pernn`` import in src/pernn is checked, at module level, inside functions and under
``TYPE_CHECKING`` alike: a function-level import does not make a back-import acceptable.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "pernn"

# The layer of each top-level name of the package; a name not listed is an error (a new module
# must say where it belongs).
CORE = {
    "__init__",
    "baselines",
    "checks",
    "config",
    "errors",
    "io",
    "logs",
    "metrics",
    "nn",
    "numerics",
    "overrides",
    "progress",
    "report",
    "repro",
    "schema",
    "stage",
    "tracking",
    "train",
}
LAYER: dict[str, str] = dict.fromkeys(CORE, "core")
LAYER.update(flux="flux", torcs="torcs", nee="nee", steering="steering", tune="tune")
LAYER.update(cli="cli", ui="cli")

# What each layer may import. A case study builds on the core and on the data package under it
# (NEE on flux-tower data, steering on TORCS), never on the other case study.
ALLOWED: dict[str, set[str]] = {
    "core": {"core"},
    "flux": {"core", "flux"},
    "torcs": {"core", "torcs"},
    "nee": {"core", "flux", "nee"},
    "steering": {"core", "torcs", "steering"},
    "tune": {"core", "flux", "torcs", "nee", "steering", "tune"},
    "cli": {"core", "flux", "torcs", "nee", "steering", "tune", "cli"},
}


def _targets(node: ast.AST) -> list[str]:
    """The top-level ``pernn`` names an import statement reaches."""
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        parts = node.module.split(".")
        if parts[0] != "pernn":
            return []
        if len(parts) == 1:  # from pernn import io, schema
            return [a.name for a in node.names]
        return [parts[1]]
    if isinstance(node, ast.Import):
        return [a.name.split(".")[1] for a in node.names if a.name.startswith("pernn.")]
    return []


def violations(src: Path) -> list[str]:
    """``file:line: a -> b`` for every import against :data:`ALLOWED`, and every module or
    imported name that has no layer."""
    found: list[str] = []
    for path in sorted(src.rglob("*.py")):
        top = path.relative_to(src).with_suffix("").parts[0]
        layer = LAYER.get(top)
        if layer is None:
            found.append(f"{path}: module {top!r} has no layer in tests/unit/test_dependencies.py")
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            for target in _targets(node):
                target_layer = LAYER.get(target)
                if target_layer is None:
                    if target.startswith("_"):  # from pernn import __version__
                        continue
                    found.append(f"{path}:{node.lineno}: imports {target!r}, which has no layer")
                elif target_layer not in ALLOWED[layer]:
                    lineno = getattr(node, "lineno", 0)
                    found.append(f"{path}:{lineno}: {top} ({layer}) -> {target} ({target_layer})")
    return found


def test_imports_run_one_way() -> None:
    assert violations(SRC) == []


@pytest.mark.parametrize(
    ("module", "line"),
    [
        ("nee/stages.py", "from pernn.tune.overrides import tuned_choice"),
        ("steering/validate.py", "from pernn.flux.validate import Check"),
        ("config.py", "import pernn.nee.config"),
    ],
)
def test_a_back_import_is_found(tmp_path: Path, module: str, line: str) -> None:
    """The check itself: a copy of the package with one back-import, even inside a function,
    fails it."""
    for path in SRC.rglob("*.py"):
        dest = tmp_path / path.relative_to(SRC)
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(path.read_text(encoding="utf-8"), encoding="utf-8")
    with open(tmp_path / module, "a", encoding="utf-8") as fh:
        fh.write(f"\n\ndef _late():\n    {line}\n")
    found = violations(tmp_path)
    assert len(found) == 1 and module in found[0], found


def test_a_new_module_needs_a_layer(tmp_path: Path) -> None:
    (tmp_path / "newthing.py").write_text("x = 1\n", encoding="utf-8")
    assert violations(tmp_path) == [
        f"{tmp_path / 'newthing.py'}: module 'newthing' has no layer in "
        "tests/unit/test_dependencies.py"
    ]

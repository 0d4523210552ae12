"""Does a run reproduce the committed numbers? Compare metric files and report tables in the
working tree with their committed versions (``git show REF:path``), value by value.

JSON files are compared leaf by leaf (numbers within ``rtol``/``atol``, everything else
exactly); CSV tables cell by cell, matched by row position and column name. Keys that describe
the run rather than its results (wall times, throughput, run ids, commits, paths of temporary
folders) are skipped: :data:`VOLATILE`. Used by ``scripts/check_repro.py``.
"""

from __future__ import annotations

import fnmatch
import io as _io
import json
import math
import re
import subprocess
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

# leaf keys (last path element) whose values are about the run, not its results
VOLATILE = re.compile(
    r"(^|_)(seconds|secs|wall|elapsed|duration|ticks_per_s|per_s|per_second|per_min|per_minute|run_id|parent_run_id|"
    r"git_commit|commit|started|finished|timestamp|hostname|pid|study)($|_)"
)
DEFAULT_GLOBS = (
    "metrics/**/*.json",
    "reports/*.json",
    "reports/flux/**/*.json",
    "reports/nee/**/*.csv",  # with the further sites' tables (reports/nee/<site>/)
    "reports/steering/*.csv",
)


@dataclass
class Difference:
    path: str
    where: str
    committed: Any
    now: Any

    def __str__(self) -> str:
        return f"{self.path}: {self.where}: committed {self.committed!r}, now {self.now!r}"


@dataclass
class FileResult:
    path: str
    status: str  # identical | within_tolerance | differs | new | missing
    differences: list[Difference] = field(default_factory=list)


def committed_text(path: str, ref: str, repo: Path) -> str | None:
    """The file's text at ``ref`` (None if it is not in that commit)."""
    proc = subprocess.run(
        ["git", "-C", str(repo), "show", f"{ref}:{path}"],
        capture_output=True,
        text=True,
        check=False,
    )
    return proc.stdout if proc.returncode == 0 else None


def _leaves(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{prefix}[{i}]")
    else:
        yield prefix, obj


def _volatile(where: str) -> bool:
    last = re.split(r"[.\[\]/]+", where.strip("]"))[-1]
    return bool(VOLATILE.search(last))


def _close(a: Any, b: Any, rtol: float, atol: float) -> bool | None:
    """True/False for two numbers (NaN equals NaN), None when they are not both numbers."""
    if isinstance(a, bool) or isinstance(b, bool):
        return None
    if isinstance(a, int | float) and isinstance(b, int | float):
        fa, fb = float(a), float(b)
        if math.isnan(fa) and math.isnan(fb):
            return True
        return math.isclose(fa, fb, rel_tol=rtol, abs_tol=atol)
    return None


def compare_values(
    path: str, pairs: Iterable[tuple[str, Any, Any]], rtol: float, atol: float
) -> FileResult:
    diffs, inexact = [], False
    for where, a, b in pairs:
        if _volatile(where) or a == b:
            continue
        close = _close(a, b, rtol, atol)
        if close is None or not close:
            diffs.append(Difference(path, where, a, b))
        else:
            inexact = True
    status = "differs" if diffs else ("within_tolerance" if inexact else "identical")
    return FileResult(path, status, diffs)


def compare_json(path: str, old: str, new: str, rtol: float, atol: float) -> FileResult:
    a, b = dict(_leaves(json.loads(old))), dict(_leaves(json.loads(new)))
    pairs = [(k, a.get(k, "<absent>"), b.get(k, "<absent>")) for k in sorted(set(a) | set(b))]
    return compare_values(path, pairs, rtol, atol)


def compare_csv(path: str, old: str, new: str, rtol: float, atol: float) -> FileResult:
    a = pd.read_csv(_io.StringIO(old))
    b = pd.read_csv(_io.StringIO(new))
    if len(a) != len(b) or list(a.columns) != list(b.columns):
        return FileResult(
            path,
            "differs",
            [Difference(path, "shape", (len(a), list(a.columns)), (len(b), list(b.columns)))],
        )
    pairs = []
    for col in a.columns:
        for i, (x, y) in enumerate(zip(a[col].tolist(), b[col].tolist(), strict=True)):
            pairs.append((f"row {i} {col}", x, y))
    return compare_values(path, pairs, rtol, atol)


def compare_file(path: str, ref: str, repo: Path, rtol: float, atol: float) -> FileResult:
    now_path = repo / path
    old = committed_text(path, ref, repo)
    if not now_path.exists():
        return FileResult(path, "missing")
    if old is None:
        return FileResult(path, "new")
    new = now_path.read_text()
    if old == new:
        return FileResult(path, "identical")
    if path.endswith(".json"):
        return compare_json(path, old, new, rtol, atol)
    return compare_csv(path, old, new, rtol, atol)


def _matches(path: str, pattern: str) -> bool:
    """``Path.glob`` semantics for a relative path: ``**/`` also matches no folder."""
    return fnmatch.fnmatchcase(path, pattern) or fnmatch.fnmatchcase(
        path, pattern.replace("**/", "")
    )


def files(repo: Path, globs: Iterable[str] = DEFAULT_GLOBS, ref: str | None = None) -> list[str]:
    """Files matching ``globs`` (paths relative to ``repo``): those in the working tree and,
    with ``ref``, those in that commit (so a file the run no longer writes is listed too)."""
    globs = list(globs)
    out = set()
    for g in globs:
        out |= {str(p.relative_to(repo)) for p in repo.glob(g) if p.is_file()}
    out -= ignored(repo, sorted(out))  # outputs git never holds (DVC-cached): nothing to compare
    if ref is not None:
        proc = subprocess.run(
            ["git", "-C", str(repo), "ls-tree", "-r", "--name-only", ref],
            capture_output=True,
            text=True,
            check=False,
        )
        out |= {f for f in proc.stdout.splitlines() if any(_matches(f, g) for g in globs)}
    return sorted(out)


def ignored(repo: Path, paths: Sequence[str]) -> set[str]:
    """The ``paths`` git ignores and does not track (``git check-ignore``): e.g. a metric file
    kept in the DVC cache instead of git."""
    if not paths:
        return set()
    proc = subprocess.run(
        ["git", "-C", str(repo), "check-ignore", "-z", "--stdin"],
        input="\0".join(paths) + "\0",
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode not in (0, 1):  # 1: none of them is ignored
        raise RuntimeError(
            f"git check-ignore in {repo} failed (exit {proc.returncode}): {proc.stderr.strip()}"
        )
    return {p for p in proc.stdout.split("\0") if p}


def check(
    repo: Path,
    ref: str = "HEAD",
    rtol: float = 1e-9,
    atol: float = 1e-12,
    globs: Iterable[str] = DEFAULT_GLOBS,
) -> list[FileResult]:
    return [compare_file(p, ref, repo, rtol, atol) for p in files(repo, globs, ref)]

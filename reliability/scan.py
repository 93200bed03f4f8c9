"""Scan the source tree for load calls that could unpickle: a syntax-tree check, not a grep.

Flagged (with import aliases resolved, e.g. ``import numpy as np``, ``from torch import load``):

* ``torch.load(...)`` without ``weights_only=True``;
* ``numpy.load(...)`` without ``allow_pickle=False``; any load/read call passing ``allow_pickle=True``
  or ``weights_only=False``;
* ``yaml.load``/``load_all`` unless ``Loader`` is a ``SafeLoader``/``CSafeLoader``; ``yaml.unsafe_load*``,
  ``yaml.full_load*``;
* any load of ``pickle``, ``_pickle``, ``cPickle``, ``dill``, ``cloudpickle``, ``joblib``, ``marshal``,
  ``shelve.open`` and ``pandas.read_pickle``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

SKIP_DIRS = {".venv", "venv", ".git", "build", "dist", "__pycache__", ".jdof-cache", "node_modules", "shared"}
PICKLERS = {"pickle", "_pickle", "cPickle", "dill", "cloudpickle", "joblib", "marshal"}
SAFE_LOADERS = {"SafeLoader", "CSafeLoader"}


@dataclass(frozen=True)
class Finding:
    path: str
    line: int
    call: str
    problem: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.call}: {self.problem}"


def _aliases(tree: ast.AST) -> dict[str, str]:
    """Local name -> dotted origin for every import in the module (any nesting level)."""
    names: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                names[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                names[a.asname or a.name] = f"{node.module}.{a.name}"
    return names


def _dotted(func: ast.expr, aliases: dict[str, str]) -> str | None:
    parts: list[str] = []
    while isinstance(func, ast.Attribute):
        parts.append(func.attr)
        func = func.value
    if not isinstance(func, ast.Name):
        return None
    parts.append(aliases.get(func.id, func.id))
    return ".".join(reversed(parts))


def _kw(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def _is_const(node: ast.expr | None, value: object) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def check_call(call: ast.Call, name: str) -> str | None:
    """The problem with one call to the dotted ``name``, or None."""
    last = name.split(".")[-1]
    loads = "load" in last or "read" in last
    if loads and (_is_const(_kw(call, "allow_pickle"), True) or _is_const(_kw(call, "weights_only"), False)):
        return "explicitly allows pickle"
    if name == "torch.load" and not _is_const(_kw(call, "weights_only"), True):
        return "torch.load without weights_only=True"
    if name in ("numpy.load", "np.load") and not _is_const(_kw(call, "allow_pickle"), False):
        return "np.load without allow_pickle=False"
    if name in ("yaml.load", "yaml.load_all"):
        loader = _kw(call, "Loader")
        if loader is None and len(call.args) > 1:
            loader = call.args[1]
        loader_name = loader.attr if isinstance(loader, ast.Attribute) else getattr(loader, "id", None)
        return None if loader_name in SAFE_LOADERS else "yaml.load without a SafeLoader (use yaml.safe_load)"
    if name.startswith("yaml.") and name.split(".")[-1] in ("unsafe_load", "unsafe_load_all", "full_load",
                                                             "full_load_all"):
        return f"{name} can construct arbitrary objects"
    root, _, rest = name.partition(".")
    if root in PICKLERS and rest in ("load", "loads", "Unpickler"):
        return "unpickling"
    if name in ("shelve.open", "pandas.read_pickle", "pd.read_pickle"):
        return "unpickling"
    return None


def scan_file(path: Path, root: Path) -> list[Finding]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    aliases = _aliases(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            name = _dotted(node.func, aliases)
            problem = check_call(node, name) if name else None
            if problem:
                found.append(Finding(str(path.relative_to(root)), node.lineno, name or "?", problem))
    return found


def python_files(root: Path) -> list[Path]:
    out = []
    for p in sorted(root.rglob("*.py")):
        if not any(part in SKIP_DIRS for part in p.relative_to(root).parts[:-1]):
            out.append(p)
    return out


def scan_tree(root: Path) -> tuple[list[Finding], int]:
    """``(findings, files scanned)`` over every ``.py`` file under ``root`` (virtualenvs etc. skipped)."""
    files = python_files(root)
    findings = [f for p in files for f in scan_file(p, root)]
    return findings, len(files)

"""The manifest's value checker: every message has the form ``FILE:LINE: key.path: problem (expected
...)``. Public so that a section parsed elsewhere (the ablation study's) reports errors the same way;
``load_manifest`` takes such sections' checkers as arguments (``sections``), so this layer imports
none of them.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Mapping

from jdof_pipe.storage import local_path
from jdof_pipe.errors import UserError
from jdof_pipe.stage import Param

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


class Checker:
    """Checks values of one manifest file, raising :class:`UserError` ``FILE:LINE: key.path: problem``
    (``lines``: the 1-based line of each key path, from :func:`load_yaml_with_lines`)."""

    def __init__(self, path: Path, lines: dict[tuple[str, ...], int]) -> None:
        self.path, self.lines = path, lines

    def fail(self, keys: tuple[str, ...], problem: str) -> UserError:
        line = None
        for n in range(len(keys), -1, -1):
            line = self.lines.get(keys[:n])
            if line:
                break
        where = f"{self.path}:{line}" if line else str(self.path)
        return UserError(f"{where}: {'.'.join(keys) or '<top>'}: {problem}")

    def mapping(self, value: Any, keys: tuple[str, ...]) -> dict[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise self.fail(keys, f"expected a mapping, got {type(value).__name__}")
        return value

    def known(self, value: Mapping[str, Any], allowed: list[str], keys: tuple[str, ...]) -> None:
        for k in value:
            if k not in allowed:
                raise self.fail(keys + (str(k),), f"unknown key (expected one of: {', '.join(allowed)})")

    def typed(self, value: Any, types: tuple[type, ...], keys: tuple[str, ...], expected: str) -> None:
        ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
        if float in types and isinstance(value, int) and not isinstance(value, bool):
            ok = True
        if not ok:
            raise self.fail(keys, f"expected {expected}, got {type(value).__name__} {value!r}")

    def existing_path(self, value: Any, keys: tuple[str, ...]) -> Path:
        self.typed(value, (str,), keys, "a path")
        p = self.expand(value, keys)
        if not p.exists():
            raise self.fail(keys, f"path does not exist: {p}")
        return p

    def expand_text(self, value: str, keys: tuple[str, ...]) -> str:
        """``value`` with its ``${VAR}`` references replaced (an unset one is an error)."""
        def sub(m: re.Match[str]) -> str:
            var = m.group(1)
            if var not in os.environ:
                raise self.fail(keys, f"environment variable ${{{var}}} is not set")
            return os.environ[var]

        return _VAR.sub(sub, value)

    def expand(self, value: str, keys: tuple[str, ...]) -> Path:
        p = Path(local_path(self.expand_text(value, keys))).expanduser()
        return p if p.is_absolute() else (self.path.parent / p).resolve()


def check_param(ck: Checker, spec: Param, value: Any, keys: tuple[str, ...]) -> None:
    """Validate one stage parameter value against its declaration."""
    if spec.choices is not None:
        if value not in spec.choices:
            raise ck.fail(keys, f"expected {spec.describe()}, got {value!r}")
        return
    types = spec.type if isinstance(spec.type, tuple) else (spec.type,)
    if value is None and type(None) in types:
        return
    ck.typed(value, types, keys, spec.describe())
    if spec.item is not None and isinstance(value, list):
        items = spec.item if isinstance(spec.item, tuple) else (spec.item,)
        for i, v in enumerate(value):
            ck.typed(v, items, keys + (str(i),), spec.describe())
    if spec.minimum is not None and isinstance(value, (int, float)) and value < spec.minimum:
        raise ck.fail(keys, f"expected {spec.describe()}, got {value!r}")

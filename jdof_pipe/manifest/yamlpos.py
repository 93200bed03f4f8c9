"""Parse YAML safely while remembering the line of every key, for error messages.

Loading is bounded: a manifest larger than :data:`MAX_BYTES`, or whose aliases expand to more than
:data:`MAX_NODES` nodes (a "billion laughs" alias bomb), is a :class:`UserError` before anything is
expanded. A key given twice in one mapping is an error naming both lines (YAML's merge key ``<<``
is exempt: it is how anchors are reused).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from jdof_pipe.errors import UserError

KeyPath = tuple[str, ...]
MAX_BYTES = 1 << 20
MAX_NODES = 100_000


def _walk(root: yaml.Node, path: Path) -> dict[KeyPath, int]:
    """The 1-based line of every key path, counting nodes as aliases expand them (bounded)."""
    lines: dict[KeyPath, int] = {}
    todo: list[tuple[yaml.Node, KeyPath]] = [(root, ())]
    count = 0
    while todo:
        node, prefix = todo.pop()
        count += 1
        if count > MAX_NODES:
            raise UserError(f"{path}: manifest expands to more than {MAX_NODES} YAML nodes "
                            "(aliases nested too deep?)")
        lines.setdefault(prefix, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            seen: dict[str, int] = {}
            for key_node, value_node in node.value:
                key, line = str(key_node.value), key_node.start_mark.line + 1
                if key in seen and key != "<<":
                    where = ".".join(prefix + (key,))
                    raise UserError(f"{path}:{line}: {where}: duplicate key (first given at line {seen[key]})")
                seen[key] = line
                lines[prefix + (key,)] = line
                todo.append((value_node, prefix + (key,)))
        elif isinstance(node, yaml.SequenceNode):
            todo.extend((item, prefix + (str(i),)) for i, item in enumerate(node.value))
    return lines


def load_yaml_with_lines(path: Path) -> tuple[Any, dict[KeyPath, int]]:
    """Return ``(data, lines)``: ``yaml.safe_load`` data and the 1-based line of each key path."""
    try:
        size = Path(path).stat().st_size
        if size > MAX_BYTES:
            raise UserError(f"{path}: manifest is {size} bytes (at most {MAX_BYTES}); is this a manifest?")
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: manifest not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read manifest ({exc})") from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        lines = _walk(node, Path(path)) if node is not None else {}
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise UserError(f"{path}{where}: malformed YAML: {problem}") from None
    if data is None:
        raise UserError(f"{path}: manifest is empty (expected a mapping with at least `stages:`)")
    return data, lines

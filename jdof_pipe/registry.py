"""The stage registry: stages are found through the ``jdof_pipe.stages`` entry-point group.

The library never imports a stage module by name; it asks the registry, which loads entry points
lazily (so ``jdof-pipe --help`` and a no-op ``run`` stay fast). Tests may build a registry from
explicit :class:`Stage` objects.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Mapping

from jdof_pipe.stage import Stage

GROUP = "jdof_pipe.stages"


class Registry:
    """Name -> :class:`Stage`, loaded on first use."""

    def __init__(self, stages: Mapping[str, Stage] | None = None) -> None:
        self._loaded: dict[str, Stage] = dict(stages or {})
        self._eps = {} if stages is not None else {ep.name: ep for ep in entry_points(group=GROUP)}

    @classmethod
    def from_entry_points(cls) -> "Registry":
        return cls()

    def names(self) -> list[str]:
        return sorted(set(self._eps) | set(self._loaded))

    def get(self, name: str) -> Stage:
        if name not in self._loaded:
            if name not in self._eps:
                raise KeyError(name)
            stage = self._eps[name].load()
            if not isinstance(stage, Stage) or stage.name != name:
                raise TypeError(f"entry point {name!r} must point to a Stage named {name!r}")
            self._loaded[name] = stage
        return self._loaded[name]

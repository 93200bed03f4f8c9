"""The stage contract: what a module in ``stages/`` declares and the runner calls.

A stage module exposes one ``STAGE = Stage(...)`` object, registered as an entry point in the
``jdof_pipe.stages`` group (see pyproject.toml). It declares, at the top of its module, its inputs
(upstream stages), parameters (with defaults: defaults live here, once; the manifest overrides
them), outputs and resources, then composes library functions in ``parts``/``run_part``/``finalize``.

Execution model. A stage's work is split into *parts* (``parts(ctx) -> [part ids]``, deterministic
and cheap to compute). Each part writes its files through a :class:`PartWriter`; the runner
commits them atomically and records a sha256 per file, so a part is either complete (its marker
exists) or absent. ``finalize`` runs once, after every part is complete, to write entry-level files
(e.g. a Parquet index concatenated from the parts).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

if TYPE_CHECKING:  # pragma: no cover
    from jdof_pipe.cache.entry import Entry
    from jdof_pipe.manifest.model import Manifest
    from jdof_pipe.registry import Registry


@dataclass(frozen=True)
class Param:
    """One stage parameter: its default, expected type and meaning.

    ``type`` is a Python type or tuple of types (``float`` also accepts ints). ``choices`` restricts
    the value to a fixed set. ``item`` gives the element type of a list parameter.
    """

    default: Any
    type: type | tuple[type, ...]
    doc: str
    choices: tuple[Any, ...] | None = None
    item: type | tuple[type, ...] | None = None
    minimum: float | None = None
    keyed: bool = True  # False: left out of the cache key (e.g. a path whose content hash is keyed instead)

    def describe(self) -> str:
        """What a valid value looks like, for error messages and ``--help``."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        names = [t.__name__ for t in (self.type if isinstance(self.type, tuple) else (self.type,))]
        text = " or ".join(names)
        if self.item is not None:
            items = self.item if isinstance(self.item, tuple) else (self.item,)
            text += " of " + " or ".join(t.__name__ for t in items)
        if self.minimum is not None:
            text += f" >= {self.minimum}"
        return text


@dataclass(frozen=True)
class Resources:
    """Per-task resources, used by local runs (``cpus`` = process-pool size) and by ``submit``."""

    cpus: int = 1
    gpus: int = 0
    nodes: int = 1  # a distributed stage's node count (srun + torchrun across nodes)
    mem: str = "4G"
    time: str = "01:00:00"
    partition: str | None = None
    account: str | None = None
    num_shards: int | None = None  # SLURM array size (None: one task per part)
    max_concurrent: int | None = None  # the ``%`` limit of a SLURM job array

    @classmethod
    def field_types(cls) -> dict[str, tuple[type, ...]]:
        """Accepted manifest types per field (``None`` is allowed for the optional ones)."""
        out: dict[str, tuple[type, ...]] = {}
        for f in fields(cls):
            t = {"int": (int,), "str": (str,)}
            base = "int" if f.name in ("cpus", "gpus", "nodes", "num_shards", "max_concurrent") else "str"
            out[f.name] = t[base]
        return out


class PartWriter:
    """Where a part writes its files: ``writer.path("shards/000001.tar")`` gives a path to write.

    Paths are relative to the entry directory; the runner stages them in a private directory and
    moves them into place (fsync + rename) only when the part returns without raising.
    """

    def __init__(self, staging: Path, part: str) -> None:
        self.staging = staging
        self.part = part
        self._rels: list[str] = []

    def path(self, rel: str) -> Path:
        """A fresh path for the entry-relative file ``rel`` (parent directories are created)."""
        rel_path = Path(rel)
        if rel_path.is_absolute() or ".." in rel_path.parts or rel in self._rels:
            raise ValueError(f"bad or duplicate part file name {rel!r}")
        self._rels.append(rel_path.as_posix())
        out = self.staging / rel_path
        out.parent.mkdir(parents=True, exist_ok=True)
        return out

    @property
    def files(self) -> list[str]:
        """Entry-relative names written so far, in the order they were requested."""
        return list(self._rels)


@dataclass
class Context:
    """What a stage's functions receive.

    ``params`` are the resolved parameters (defaults overridden by the manifest); ``inputs`` maps
    each input role to the upstream stage's complete :class:`Entry`; ``entry`` is this stage's own
    entry (in ``finalize`` its parts are complete and readable); ``registry`` is the stage registry
    the run resolved with (a stage that builds other stages' entries, e.g. the trainer's mask
    refresh, uses it; None: the installed entry points).
    """

    stage: "Stage"
    params: dict[str, Any]
    manifest: "Manifest"
    inputs: dict[str, "Entry"]
    entry: "Entry"
    seed: int = 0
    deterministic: bool = False
    registry: "Registry | None" = None


InputsFn = Callable[[Mapping[str, Any], "Manifest"], dict[str, str]]


@dataclass(frozen=True)
class Stage:
    """A stage declaration. See the module docstring for the execution model.

    * ``inputs(params, manifest) -> {role: upstream stage name}`` (or a fixed mapping);
    * ``key_extra(params, manifest) -> dict``: anything outside the cache that the output depends
      on (a dataset root, a split file's sha256), folded into the cache key;
    * ``validate(params, manifest)``: cross-field checks, raising :class:`UserError`;
    * ``notes(entry) -> [line]``: what a user should see once the entry is complete (e.g. the split
      entries the shard stage skipped); the runner prints each line after the stage's status line;
    * ``seeded``: the output depends on the manifest's ``seed`` (``Context.seed``: a synthetic
      world, initial weights, sample order, the untrained reference nets); the seed then enters the
      cache key, so changing it rebuilds this stage and what depends on it, and nothing else.
    """

    name: str
    version: str
    doc: str
    params: dict[str, Param]
    outputs: Sequence[str]
    parts: Callable[[Context], list[str]]
    run_part: Callable[[Context, str, PartWriter], None]
    inputs: Mapping[str, str] | InputsFn = field(default_factory=dict)
    finalize: Callable[[Context, PartWriter], None] | None = None
    key_extra: Callable[[Mapping[str, Any], "Manifest"], dict[str, Any]] | None = None
    validate: Callable[[Mapping[str, Any], "Manifest"], None] | None = None
    resources: Resources = field(default_factory=Resources)
    sharded: bool = True
    seeded: bool = False
    distributed: bool = False  # True: under torchrun every rank runs run_part; rank 0 commits
    params_from: str | None = None  # start from this stage's manifest params (its own section on top)
    not_inherited: tuple[str, ...] = ()  # ... except these keys
    notes: Callable[["Entry"], list[str]] | None = None

    def input_roles(self, params: Mapping[str, Any], manifest: "Manifest") -> dict[str, str]:
        """Resolve ``inputs`` to ``{role: stage name}`` for these params."""
        if callable(self.inputs):
            return dict(self.inputs(params, manifest))
        return dict(self.inputs)

    def defaults(self) -> dict[str, Any]:
        return {k: p.default for k, p in self.params.items()}

    def keyed_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The params that enter the cache key (those declared ``keyed=False`` are left out)."""
        return {k: v for k, v in params.items() if k not in self.params or self.params[k].keyed}

"""Many scenes of one kind evaluated as one batch: a joint calibration runs
every curve of a dataset for every walker in a single vectorized call."""
from __future__ import annotations

from dataclasses import fields
from functools import lru_cache

import numpy as np

from .scene import Scene

_CONSTANTS = tuple(f.name for f in fields(Scene) if f.name not in ("kind", "grain", "variant")) + ("grain",)


class SceneStack:
    """Scenes of one kind and variant, each repeated ``n`` times: duck-types
    as a :class:`Scene` whose constants are arrays of length n·len(scenes)."""

    def __init__(self, scenes: list[Scene], n: int):
        models = {(s.kind, s.variant) for s in scenes}
        if len(models) != 1:
            raise ValueError(f"a stack holds scenes of one kind and variant, got {sorted(models)}")
        self.kind, self.variant = models.pop()
        self.physics = scenes[0].physics
        self.scenes = list(scenes)
        for name in _CONSTANTS:
            values = [np.nan if getattr(s, name) is None else getattr(s, name) for s in scenes]
            column = np.repeat(np.asarray(values, dtype=float), n)
            column.flags.writeable = False  # a stack is shared (see stack_of)
            setattr(self, name, column)

    @property
    def parameters(self):
        return self.physics.PARAMETERS

    @property
    def silo_area(self):
        return np.pi * self.silo_diameter**2 / 4

    def label(self):
        return f"{len(self.scenes)} {self.kind} scenes"


@lru_cache(maxsize=64)
def stack_of(scenes: tuple[Scene, ...], n: int) -> SceneStack:
    """The :class:`SceneStack` of ``scenes``, each repeated ``n`` times, built
    once: a calibration stacks the same scenes at the same batch size at
    every step."""
    return SceneStack(list(scenes), n)

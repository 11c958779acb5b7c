"""Many scenes of one kind evaluated as one batch: a joint calibration runs
every curve of a dataset for every walker in a single vectorized call."""
from __future__ import annotations

from dataclasses import fields

import numpy as np

from .scene import PARAMETERS, Scene

_CONSTANTS = tuple(f.name for f in fields(Scene) if f.name not in ("kind", "grain")) + ("grain",)


class SceneStack:
    """Scenes of one kind, each repeated ``n`` times: duck-types as a
    :class:`Scene` whose constants are arrays of length n·len(scenes)."""

    def __init__(self, scenes: list[Scene], n: int):
        kinds = {s.kind for s in scenes}
        if len(kinds) != 1:
            raise ValueError(f"a stack holds scenes of one kind, got {', '.join(sorted(kinds))}")
        self.kind = kinds.pop()
        self.scenes = list(scenes)
        for name in _CONSTANTS:
            values = [np.nan if getattr(s, name) is None else getattr(s, name) for s in scenes]
            setattr(self, name, np.repeat(np.asarray(values, dtype=float), n))

    @property
    def parameters(self):
        return PARAMETERS[self.kind]

    @property
    def silo_area(self):
        return np.pi * self.silo_diameter**2 / 4

    def label(self):
        return f"{len(self.scenes)} {self.kind} scenes"

"""Turning a parameter mapping into a batch, and recording which entries of the
batch lie outside the model's domain (docs/physics.md, "Domain of validity")."""
from __future__ import annotations

import numpy as np


def as_column(x):
    """``x`` as a column (n, 1) to broadcast against (n, T) curves; scalars
    (the constants of one scene) stay scalars."""
    return np.reshape(x, (-1, 1)) if np.ndim(x) else x


def as_batch(scene, params) -> tuple[dict[str, np.ndarray], int]:
    """The parameters ``scene`` needs as float arrays of one common length n.

    ``params`` maps names to floats or 1-D arrays; extra names are ignored (one
    dict may serve many scenes), a missing one raises ``ValueError``.
    """
    missing = [name for name in scene.parameters if name not in params]
    if missing:
        raise ValueError(
            f"{scene.kind} scene needs parameter(s) {', '.join(missing)}; got {', '.join(sorted(params)) or 'none'}"
        )
    arrays = {}
    for name in scene.parameters:
        try:
            value = np.asarray(params[name], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {name} must be numeric, got {params[name]!r}") from None
        if value.ndim > 1:
            raise ValueError(f"parameter {name} must be a float or a 1-D array, got shape {value.shape}")
        arrays[name] = np.atleast_1d(value)
    lengths = {a.size for a in arrays.values()} - {1}
    if len(lengths) > 1:
        shapes = ", ".join(f"{k}: {v.size}" for k, v in arrays.items())
        raise ValueError(f"parameter arrays have different lengths ({shapes})")
    n = lengths.pop() if lengths else 1
    return {k: v.copy() if v.size == n else np.full(n, v[0]) for k, v in arrays.items()}, n


class Domain:
    """Validity of each entry of a batch, with the first reason it failed.

    Checks are applied in order; an entry keeps the reason of the first check
    that refused it.  ``reason`` is ``""`` where the entry is valid.
    """

    def __init__(self, n: int):
        self.valid = np.ones(n, dtype=bool)
        self._reason: dict[int, str] = {}

    def refuse(self, bad, message) -> None:
        """Mark entries where ``bad`` is True; ``message(i)`` says why for entry i."""
        bad = np.asarray(bad, dtype=bool) & self.valid
        if not bad.any():
            return
        for i in np.flatnonzero(bad):
            self._reason[int(i)] = message(i)
        self.valid &= ~bad

    def require_within(self, p: dict[str, np.ndarray], limits: dict[str, tuple[float, float]]) -> None:
        """Refuse non-finite values and values outside each parameter's open
        physical range ``limits[name] = (lo, hi)``."""
        for name, value in p.items():
            lo, hi = limits[name]
            with np.errstate(invalid="ignore"):
                if np.all((value > lo) & (value < hi) & np.isfinite(value)):
                    continue
            self.refuse(~np.isfinite(value), lambda i, n=name, v=value: f"{n}={v[i]} is not finite")
            if hi == np.inf:
                self.refuse(~(value > lo), lambda i, n=name, v=value, lo=lo: (
                    f"{n}={v[i]} must be positive" if lo == 0 else f"{n}={v[i]} must exceed {lo:g}"))
            else:
                self.refuse(~((value > lo) & (value < hi)),
                            lambda i, n=name, v=value, lo=lo, hi=hi: f"{n}={v[i]} outside ({lo:g}, {hi:g})")

    @property
    def reason(self) -> np.ndarray:
        width = max((len(m) for m in self._reason.values()), default=1)
        out = np.zeros(self.valid.size, dtype=f"<U{width}")
        for i, message in self._reason.items():
            out[i] = message
        return out

    def substitute_invalid(self, p: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``p`` with invalid entries replaced by the first valid one, so the
        physics can run on the whole batch without warnings; their results are
        overwritten with NaN afterwards."""
        if self.valid.all() or not self.valid.any():
            return p
        first = np.flatnonzero(self.valid)[0]
        return {k: np.where(self.valid, v, v[first]) for k, v in p.items()}

"""What a curve can observe (docs/guide/curves.md): the mass in the silo, the
flow rate Q(t), and the liquid and grain levels h_l(t), h_s(t) above the
orifice plane.  Each has its column in the curve file, its unit there, the
model's output that predicts it, and its noise: the row's own standard
deviation column, or the priors file's σ of the curve's scene kind.

The mass keeps the priors' observation model (iid or OU, with a tare); the
flow rate and the levels are independent Gaussian readings (video frames and
flow meters err independently at their sampling rates).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Observable:
    """One kind of observation.

    Attributes
    ----------
    name : str
        Its name in the pointwise log-likelihood's ``observable`` coordinate
        and the model's :class:`~silo_uq.model.SimulationResult` field.
    column : str
        Its column in the curve file.
    sd_column : str
        The column of a row's own standard deviation, in ``unit``.
    unit : str
        The unit of both columns and of its σ in the priors file.
    to_si : float
        Factor from ``unit`` to SI (kg, kg/s, m).
    noise_prefix : str
        Its σ in the priors file is ``<noise_prefix><kind>``.
    """

    name: str
    column: str
    sd_column: str
    unit: str
    to_si: float
    noise_prefix: str

    def noise_name(self, kind: str) -> str:
        """The priors-file name of this observable's σ for scenes of ``kind`` (``sigma_flow_mixture``)."""
        return f"{self.noise_prefix}{kind}"

    def noise_sd(self, kind: str, params, own_sd):
        """The standard deviation [SI] of each reading, as the likelihood
        takes it: the row's own ``own_sd`` where finite, else each draw's σ
        of ``kind`` in ``params`` (name → (n,) array, in ``unit``), (n, rows);
        NaN where neither is known."""
        sigma = params.get(self.noise_name(kind))
        drawn = np.nan if sigma is None else np.reshape(np.asarray(sigma, dtype=float), (-1, 1)) * self.to_si
        return np.where(np.isfinite(own_sd), own_sd, drawn)


MASS = Observable("mass", "mass_g", "mass_sd_g", "g", 1e-3, "sigma_")
FLOW_RATE = Observable("flow_rate", "flow_rate_g_s", "flow_rate_sd_g_s", "g/s", 1e-3, "sigma_flow_")
LEVEL_LIQUID = Observable("level_liquid", "level_liquid_cm", "level_sd_cm", "cm", 1e-2, "sigma_level_")
LEVEL_GRAINS = Observable("level_grains", "level_grains_cm", "level_sd_cm", "cm", 1e-2, "sigma_level_")

#: Every observable, the mass first (the order of each curve's observations in the likelihood).
OBSERVABLES = (MASS, FLOW_RATE, LEVEL_LIQUID, LEVEL_GRAINS)
#: The observables other than the mass, by name.
OTHERS = {o.name: o for o in OBSERVABLES[1:]}

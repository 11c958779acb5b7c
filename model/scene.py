"""The silo set-ups a discharge can be computed for (SPEC §2).

A :class:`Scene` is one plain, immutable description of an experiment: what is
in the silo (``kind``), the orifice and grain diameters and the fill.  All
values are SI (m, kg/m³, Pa·s, m/s²).  Uncertain quantities (φ, C_d, …) are not
part of the scene; they are the *parameters* passed to :func:`model.simulate`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

KINDS = ("dry", "water", "mixture")

#: Parameters each kind of scene needs, in the order they are reported.
PARAMETERS = {
    "dry": ("phi", "C", "k"),
    "water": ("Cd",),
    "mixture": ("phi", "Cd", "kozeny", "beta"),
}

#: The paper's grid: apertures D [m] and grain diameters d [m].
APERTURES = (3.1e-3, 4.3e-3, 5.4e-3, 6.3e-3)
GRAINS = (100e-6, 250e-6, 480e-6, 690e-6)


@dataclass(frozen=True)
class Scene:
    """One silo experiment.

    Parameters
    ----------
    kind : {"dry", "water", "mixture"}
        Dry grains (Beverloo), water (Torricelli–Bernoulli) or grains
        sedimented in water (Kozeny–Carman + Bernoulli).
    aperture : float
        Orifice diameter D [m].
    grain : float, optional
        Grain diameter d [m]; required for dry and mixture, refused for water.
    silo_diameter, fill_liquid, fill_grains, rho_grain, rho_liquid, viscosity, g
        The paper's set-up by default (SPEC §2): 0.044 m, 0.52 m, 0.26 m,
        2660 kg/m³, 1000 kg/m³, 1.0e-3 Pa·s, 9.81 m/s².

    Raises
    ------
    ValueError
        For an unknown kind, a non-finite or non-positive dimension, a missing
        or superfluous grain size, an aperture not smaller than the silo, or a
        mixture whose liquid does not stand above the grains.
    """

    kind: str
    aperture: float
    grain: float | None = None
    silo_diameter: float = 0.044
    fill_liquid: float = 0.52
    fill_grains: float = 0.26
    rho_grain: float = 2660.0
    rho_liquid: float = 1000.0
    viscosity: float = 1.0e-3
    g: float = 9.81

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown scene kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if self.kind == "water":
            if self.grain is not None:
                raise ValueError("a water scene has no grain size (grain must be None)")
        elif self.grain is None:
            raise ValueError(f"a {self.kind} scene needs a grain size (grain, in m)")
        for f in fields(self):
            if f.name == "kind" or (f.name == "grain" and self.grain is None):
                continue
            value = getattr(self, f.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"scene {f.name} must be a number, got {value!r}") from None
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"scene {f.name} must be finite and positive, got {value!r}")
            object.__setattr__(self, f.name, value)
        if self.aperture >= self.silo_diameter:
            raise ValueError(
                f"aperture {self.aperture} m must be smaller than the silo diameter {self.silo_diameter} m"
            )
        if self.kind == "mixture" and self.fill_liquid <= self.fill_grains:
            raise ValueError(
                f"mixture fill_liquid {self.fill_liquid} m must exceed fill_grains {self.fill_grains} m"
            )

    @property
    def parameters(self) -> tuple[str, ...]:
        """Names of the parameters this scene needs (SPEC §2)."""
        return PARAMETERS[self.kind]

    @property
    def silo_area(self) -> float:
        """Inner cross-section S1 [m²]."""
        return math.pi * self.silo_diameter**2 / 4

    def label(self) -> str:
        """Short human-readable name, e.g. ``mixture D=4.3 mm d=250 µm``."""
        text = f"{self.kind} D={self.aperture * 1e3:g} mm"
        if self.grain is not None:
            text += f" d={self.grain * 1e6:g} µm"
        return text


def paper_grid(kind: str) -> list[Scene]:
    """The paper's scenes of one kind: 16 (D, d) for dry and mixture, 4 D for water."""
    if kind == "water":
        return [Scene("water", D) for D in APERTURES]
    return [Scene(kind, D, d) for D in APERTURES for d in GRAINS]

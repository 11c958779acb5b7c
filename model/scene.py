"""The silo set-ups a discharge can be computed for (docs/physics.md).

A :class:`Scene` is one plain, immutable description of an experiment: what is
in the silo (``kind``), the orifice and grain diameters and the fill.  All
values are SI (m, kg/m³, Pa·s, m/s²).  Uncertain quantities (φ, C_d, …) are not
part of the scene; they are the *parameters* passed to :func:`model.simulate`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from . import registry

#: Lengths and properties are stored rounded to this many significant digits,
#: so that a scene is the same object whatever unit conversion it came through
#: (3.1 mm * 1e-3 and 3.1e-3 differ in the last bit); scenes compare and hash
#: by their whole set-up.
_DIGITS = 15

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
        The paper's set-up by default (docs/physics.md): 0.044 m, 0.52 m, 0.26 m,
        2660 kg/m³, 1000 kg/m³, 1.0e-3 Pa·s, 9.81 m/s².
    variant : str
        Which registered physics of the kind computes it (``model.registry``);
        "paper" (docs/physics.md) by default.

    Raises
    ------
    ValueError
        For an unknown kind, a non-finite or non-positive dimension, a missing
        or superfluous grain size, an aperture not smaller than the silo, or a
        mixture whose liquid does not stand above the grains; a value that
        looks like millimetres where metres are expected is named as such.

    Examples
    --------
    >>> from silo_uq.model import Scene
    >>> Scene("mixture", aperture=4.3e-3, grain=250e-6).parameters
    ('phi', 'Cd', 'kozeny', 'beta')
    >>> Scene("water", 5e-3, silo_diameter=0.05).parameters
    ('Cd',)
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
    variant: str = registry.DEFAULT_VARIANT

    def __post_init__(self):
        registry.physics(self.kind, self.variant)  # ValueError for an unknown kind or variant
        if self.kind == "water":
            if self.grain is not None:
                raise ValueError("a water scene has no grain size (grain must be None)")
        elif self.grain is None:
            raise ValueError(f"a {self.kind} scene needs a grain size (grain, in m)")
        for f in fields(self):
            if f.name in ("kind", "variant") or (f.name == "grain" and self.grain is None):
                continue
            value = getattr(self, f.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"scene {f.name} must be a number, got {value!r}") from None
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"scene {f.name} must be finite and positive, got {value!r}")
            object.__setattr__(self, f.name, float(f"{value:.{_DIGITS}g}"))
        if self.aperture >= self.silo_diameter:
            raise ValueError(
                f"aperture {self.aperture} m must be smaller than the silo diameter {self.silo_diameter} m"
                + _unit_hint(self.aperture, "mm", 1e-3, self.silo_diameter)
            )
        if self.grain is not None and self.grain >= self.silo_diameter:
            raise ValueError(f"grain {self.grain} m must be smaller than the silo diameter {self.silo_diameter} m"
                             + _unit_hint(self.grain, "µm", 1e-6, self.aperture))
        if self.kind == "mixture" and self.fill_liquid <= self.fill_grains:
            raise ValueError(
                f"mixture fill_liquid {self.fill_liquid} m must exceed fill_grains {self.fill_grains} m"
            )

    @property
    def physics(self):
        """The registered physics that computes this scene."""
        return registry.physics(self.kind, self.variant)

    @property
    def parameters(self) -> tuple[str, ...]:
        """Names of the parameters this scene needs (docs/physics.md)."""
        return self.physics.PARAMETERS

    @property
    def setup(self) -> dict[str, float]:
        """The fields of the set-up this scene's physics reads, SI units."""
        return {name: getattr(self, name) for name in self.physics.SETUP}

    def with_variant(self, variant: str) -> Scene:
        """The same set-up computed by another variant of its kind's physics."""
        return replace(self, variant=variant)

    @property
    def silo_area(self) -> float:
        """Inner cross-section S1 [m²]."""
        return math.pi * self.silo_diameter**2 / 4

    def label(self) -> str:
        """Short human-readable name, e.g. ``mixture D=4.3 mm d=250 µm``."""
        text = f"{self.kind} D={self.aperture * 1e3:g} mm"
        if self.grain is not None:
            text += f" d={self.grain * 1e6:g} µm"
        if self.variant != registry.DEFAULT_VARIANT:
            text += f" [{self.variant}]"
        return text

    def setup_label(self) -> str:
        """The set-up in words, e.g. ``silo 44 mm, liquid 52 cm, grains 26 cm, ...``."""
        parts = {"silo_diameter": ("silo", 1e3, "mm"), "fill_liquid": ("liquid", 1e2, "cm"),
                 "fill_grains": ("grains", 1e2, "cm"), "rho_grain": ("rho_s", 1, "kg/m3"),
                 "rho_liquid": ("rho_l", 1, "kg/m3"), "viscosity": ("eta", 1e3, "mPa s"), "g": ("g", 1, "m/s2")}
        return ", ".join(f"{parts[k][0]} {v * parts[k][1]:.6g} {parts[k][2]}" for k, v in self.setup.items())


def paper_grid(kind: str, variant: str = registry.DEFAULT_VARIANT) -> list[Scene]:
    """The paper's scenes of one kind: 16 (D, d) for dry and mixture, 4 D for water."""
    if kind == "water":
        return [Scene("water", D, variant=variant) for D in APERTURES]
    return [Scene(kind, D, d, variant=variant) for D in APERTURES for d in GRAINS]


def _unit_hint(value: float, unit: str, scale: float, limit: float) -> str:
    """``"; Scene takes SI units (m): ..."`` when ``value`` [m] is a metre or more (no silo's aperture or grain
    is) and would fit below ``limit`` [m] read in ``unit``."""
    if value >= 1.0 and value * scale < limit:
        return f"; Scene takes SI units (m): {value:g} looks like {unit}, i.e. {value * scale:g} m"
    return ""

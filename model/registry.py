"""The physics of each scene, keyed by (kind, variant).

An entry is any object (a module, usually) with this small protocol, in the
spirit of emcee's ``Move``: a new model variant is one module plus one
:func:`register` call, and nothing else in silo-uq needs to change.

``PARAMETERS``
    names of the parameters it needs, in the order they are reported;
``LIMITS``
    name → (lo, hi): the open physical range of each of its parameters;
``NOMINAL``
    name → the paper's (or the variant's) nominal value of each parameter;
``QOI_PARAMETERS``
    QoI name → the parameters that can change it (absent: not defined);
``PINNED_QOI``
    the QoI whose time a curve's data pin most sharply (the mixture's surge,
    the others' emptying): the sampler moves a curve's opening time along
    it when the physics moves;
``POINT_COST``
    the relative cost of evaluating one data point (a dry point is 1), by
    which the sampler shares the curves out between processes;
``SETUP``
    the :class:`~model.Scene` fields the physics reads (a scene's set-up);
``check(scene, p, domain)``
    refuses the entries of a batch outside its domain (see ``batch.Domain``);
``scene_limits(scene)``, ``LIMIT_REASONS``
    name → (lo, hi): bounds on a parameter that depend on the scene (e.g. β
    below the value at which the liquid meets the bed), may be empty; and
    name → why, in words;
``initial_mass(scene, p)``, ``qoi(scene, p, nodes)``, ``curve(scene, p, t, nodes)``
    the physics, numpy in, numpy out (see ``model.discharge``);
``flow_at_level(scene, p, levels)``
    optional: Q(h_s) of a mixture;
``level_slope(scene, p)``
    optional: b of a mixture's level coupling h_l = a + (1 + b)·h_s;
``PRIOR_DRAWN``
    optional: the parameters that stop acting where the variant's effect
    vanishes (the jet's n_c when its excess viscosity A → 0), which the data
    may then leave at their prior; the sampler also draws them from it.
"""
from __future__ import annotations

_ENTRIES: dict[tuple[str, str], object] = {}
_REQUIRED = ("PARAMETERS", "LIMITS", "NOMINAL", "QOI_PARAMETERS", "PINNED_QOI", "POINT_COST", "SETUP", "check",
             "scene_limits", "LIMIT_REASONS", "initial_mass", "qoi", "curve")
DEFAULT_VARIANT = "paper"


def register(kind: str, variant: str, physics) -> None:
    """Make ``physics`` the model of scenes of ``kind`` with ``variant``.

    Raises ``ValueError`` if the entry misses part of the protocol, or if
    one of its parameters is already known with other physical limits.
    """
    missing = [name for name in _REQUIRED if not hasattr(physics, name)]
    if missing:
        raise ValueError(f"physics ({kind}, {variant}) lacks {', '.join(missing)}")
    for name in physics.PARAMETERS:
        known = parameter_limits().get(name)
        if known is not None and tuple(known) != tuple(physics.LIMITS[name]):
            raise ValueError(f"parameter {name} is already registered with limits {known}, "
                             f"not {physics.LIMITS[name]}")
    _ENTRIES[(kind, variant)] = physics


def unregister(kind: str, variant: str) -> None:
    """Remove an entry (the paper's physics cannot be removed)."""
    if variant == DEFAULT_VARIANT:
        raise ValueError("the paper's physics cannot be unregistered")
    _ENTRIES.pop((kind, variant), None)


def physics(kind: str, variant: str = DEFAULT_VARIANT):
    """The registered physics of (kind, variant); ``ValueError`` if none."""
    try:
        return _ENTRIES[(kind, variant)]
    except KeyError:
        if not any(k == kind for k, _ in _ENTRIES):
            raise ValueError(f"unknown scene kind {kind!r}; expected one of {', '.join(kinds())}") from None
        raise ValueError(f"no variant {variant!r} of the {kind} physics; known: {', '.join(variants(kind))}") from None


def kinds() -> tuple[str, ...]:
    """The scene kinds, in registration order."""
    return tuple(dict.fromkeys(kind for kind, _ in _ENTRIES))


def variants(kind: str) -> tuple[str, ...]:
    return tuple(v for k, v in _ENTRIES if k == kind)


def has(kind: str, variant: str) -> bool:
    return (kind, variant) in _ENTRIES


def parameter_limits() -> dict[str, tuple[float, float]]:
    """Every registered parameter → its open physical range, in registration order."""
    limits = {}
    for entry in _ENTRIES.values():
        for name in entry.PARAMETERS:
            limits.setdefault(name, tuple(entry.LIMITS[name]))
    return limits


def nominal() -> dict[str, float]:
    """Every registered parameter → its nominal value (the first entry's)."""
    values = {}
    for entry in _ENTRIES.values():
        for name in entry.PARAMETERS:
            values.setdefault(name, entry.NOMINAL[name])
    return values

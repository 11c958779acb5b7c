"""One description of a study, carried through sensitivity → calibration →
propagation (in the spirit of SALib's ``ProblemSpec``).

A :class:`Study` holds the curves with their full scenes, the priors, the
model variant, the noise model, the scenes to report, the seed and the
executor.  It is validated once, at construction, before anything is
written; it is stored in ``posterior.nc`` (``to_json``; the curves' arrays
live in the file's own groups) and read back by ``propagate``; and its
:meth:`~Study.fingerprint` identifies the chain it determines, so that a
stored chain is resumed only by the same study.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

from silo_uq import model

from .curves import Curve, CurveSet
from .likelihood import Likelihood
from .measured import MeasuredQois
from . import noise as noise_models
from .priors import PriorSet, noise_name, priors_from_tables

class StudyError(ValueError):
    """A study that cannot be run as described, with why in one line."""


def scene_to_dict(scene: model.Scene) -> dict:
    return dataclasses.asdict(scene)


def scene_from_dict(fields: dict) -> model.Scene:
    return model.Scene(**fields)


def paper_scenes(kinds=None, variant: str = "paper") -> list[model.Scene]:
    """The paper's grid (16 dry, 4 water, 16 mixture), of ``kinds`` only if given."""
    return [s for kind in model.KINDS if kinds is None or kind in kinds
            for s in model.paper_grid(kind, variant if model.registry.has(kind, variant) else "paper")]


@dataclass(eq=False)
class Study:
    """What a study is run on, and how.

    Parameters
    ----------
    curves : CurveSet or None
        The data; None for a sensitivity analysis of ``scenes`` alone.
    priors : PriorSet
    variant : str
        Model variant of the physics (``model.registry``), applied to every
        scene whose kind has it; "paper" (docs/physics.md) by default.
    scenes : sequence of Scene, optional
        The scenes to report; default: the data's own scenes.
    seed : int
    workers : int
        Processes of the executor (``uq.executor``).
    sampler : dict
        Settings of the MCMC that change its chain (walkers, start,
        errors_in_variables).
    physics : bool
        Whether the study runs the physics (False: a measurement from the
        data alone, whose priors need only the observation model, so the
        physics' priors are not asked for).
    measured : MeasuredQois, optional
        Measured QoIs observed beside the curves (``--measured``,
        :func:`uq.measured.read_measured`; docs/guide/measured.md).
    """

    curves: CurveSet | None
    priors: PriorSet
    variant: str = "paper"
    scenes: tuple | None = None
    seed: int = 2018
    workers: int = 2
    sampler: dict = field(default_factory=dict)
    physics: bool = True
    measured: MeasuredQois | None = None

    def __post_init__(self):
        if not any(model.registry.has(kind, self.variant) for kind in model.KINDS):
            known = sorted({v for k in model.KINDS for v in model.registry.variants(k)})
            raise StudyError(f"unknown model variant {self.variant!r}; known: {', '.join(known)}")
        if self.workers < 1:
            raise StudyError(f"workers must be at least 1, got {self.workers}")
        if self.curves is not None:
            self.curves = dataclasses.replace(self.curves, curves=tuple(
                dataclasses.replace(c, scene=self.with_variant(c.scene)) for c in self.curves))
        if self.measured is not None:
            ids = {c.id for c in self.curves or ()}
            twice = next((r for r in self.measured if r.curve and r.curve in ids), None)
            if twice is not None:
                raise StudyError(f"{self.measured.path}, line {twice.line}: curve {twice.curve!r} is also in --data "
                                 "(the same data twice); leave its measured rows out, or the curve")
            self.measured = self.measured.with_scenes(self.with_variant)
        if self.scenes is not None:
            self.scenes = tuple(dict.fromkeys(self.with_variant(s) for s in self.scenes))
            if not self.scenes:
                raise StudyError("no scene to report")
        if self.physics:
            self.check_priors()

    @property
    def noise(self) -> str:
        """The observation model of the likelihood: the priors file's [noise] model."""
        return self.priors.noise_model

    def with_variant(self, scene: model.Scene) -> model.Scene:
        """``scene`` computed by the study's variant where its kind has one."""
        if model.registry.has(scene.kind, self.variant):
            return scene.with_variant(self.variant)
        return scene

    def check_priors(self) -> None:
        """Every parameter the curves and the reported scenes need has a prior."""
        missing = {}
        for scene in ([c.scene for c in self.curves or ()] + list(self.scenes or ())
                      + [r.scene for r in self.measured or ()]):
            for name in scene.parameters:
                if name not in self.priors:
                    missing.setdefault(name, scene.label())
        if missing:
            where = "; ".join(f"{name} (needed by {label})" for name, label in missing.items())
            raise StudyError(f"the priors lack {where}; add them to {self.priors.path}")

    def priors_in_use(self) -> PriorSet:
        """The priors of what the study uses: the physics of its curves and
        reported scenes, and with curves their noise, own parameters and
        hyperparameters (a partial priors file's defaults for other kinds
        are left out)."""
        names = {n for s in [c.scene for c in self.curves or ()] + list(self.report_scenes) for n in s.parameters}
        if self.curves is not None:
            kinds = {c.scene.kind for c in self.curves}
            names |= {noise_name(k) for k in kinds} | set(self.priors.per_curve)
            names |= {n for k in kinds for n in noise_models.parameter_names(noise_models.get(self.noise), k)}
            names |= {h for prior in self.priors.per_curve.values() for h in prior.hyper.values()}
        return self.priors.subset(names)

    @property
    def report_scenes(self) -> tuple:
        """The scenes to report: those asked for, else the data's own (in order)."""
        if self.scenes is not None:
            return self.scenes
        if self.curves is None:
            return tuple(paper_scenes(variant=self.variant))
        return tuple(dict.fromkeys(c.scene for c in self.curves))

    def likelihood(self) -> Likelihood:
        """The likelihood of the curves (``StudyError`` if there are none)."""
        if self.curves is None:
            raise StudyError("the study has no curves to calibrate against")
        return Likelihood(self.curves.curves, self.priors,
                          errors_in_variables=bool(self.sampler.get("errors_in_variables", False)),
                          measured=self.measured)

    def fingerprint(self) -> dict:
        """What identifies the chain beyond what ``uq.sampler.fingerprint``
        covers (every number and the whole scene of every curve, every prior,
        the seed and the sampler's settings): the variant and the noise model,
        by name, and every measured QoI.  The scenes to report and the executor change no number of
        the chain, so a stored chain survives a change of either."""
        measured = None if self.measured is None else [r.to_record() for r in self.measured]
        return {"variant": self.variant, "noise": self.noise} | ({"measured": measured} if measured else {})

    def to_json(self) -> str:
        """The description as JSON; the curves' arrays are not included (they
        are stored beside it, see ``uq.posterior``)."""
        curves = None if self.curves is None else {
            "path": self.curves.path, "comments": list(self.curves.comments),
            "curves": [{"id": c.id, "scene": scene_to_dict(c.scene), "lines": list(c.lines)} for c in self.curves]}
        return json.dumps({
            "curves": curves, "priors": {"path": self.priors.path, "tables": self.priors.to_tables(),
                       "origins": self.priors.origins},
            "variant": self.variant, "noise": self.noise,
            "scenes": None if self.scenes is None else [scene_to_dict(s) for s in self.scenes],
            "seed": self.seed, "workers": self.workers, "sampler": self.sampler,
            "measured": None if self.measured is None else self.measured.to_records()}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, arrays=None) -> Study:
        """The study of :meth:`to_json`; ``arrays(curve_id)`` gives each curve's
        {time, mass, mass_sd, time_sd} (None: a study without curves)."""
        d = json.loads(text)
        priors = priors_from_tables(d["priors"]["tables"], d["priors"]["path"], d["priors"].get("origins"))
        curves = None
        if d["curves"] is not None:
            rebuilt = tuple(Curve(id=c["id"], scene=scene_from_dict(c["scene"]), lines=tuple(c["lines"]),
                                  **arrays(c["id"])) for c in d["curves"]["curves"])
            curves = CurveSet(path=d["curves"]["path"], curves=rebuilt, comments=tuple(d["curves"]["comments"]))
        scenes = None if d["scenes"] is None else tuple(scene_from_dict(s) for s in d["scenes"])
        measured = None if d.get("measured") is None else MeasuredQois.from_records(d["measured"])
        return cls(curves=curves, priors=priors, variant=d["variant"], scenes=scenes,
                   seed=d["seed"], workers=d["workers"], sampler=d["sampler"], measured=measured)

    def replace(self, **changes) -> Study:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def parse_scenes(text: str, study=None) -> list:
    """Scenes from text (``--scenes``): ``paper``, a kind, or
    ``kind:D_mm[:d_um]``, comma-separated (``StudyError`` naming a bad
    item).  With a ``study``, ``paper`` keeps the kinds its priors cover,
    and a named scene takes the set-up its kind's curves share."""
    from .curves import scene_from_columns

    scenes = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        kind, *sizes = item.split(":")
        if kind == "paper" and not sizes:
            covered = [k for k in model.KINDS if study is None
                       or all(n in study.priors for n in model.registry.physics(k).PARAMETERS)]
            scenes += paper_scenes(covered)
            continue
        if kind not in model.KINDS:
            raise StudyError(f"--scenes {item!r}: unknown kind {kind!r}; expected paper or one of "
                             f"{', '.join(model.KINDS)}")
        if not sizes:
            scenes += model.paper_grid(kind)
            continue
        expected = 1 if kind == "water" else 2
        if len(sizes) != expected:
            form = "water:D_mm" if kind == "water" else f"{kind}:D_mm:d_um"
            raise StudyError(f"--scenes {item!r}: a {kind} scene is written {form}")
        try:
            values = [float(s) for s in sizes]
            scenes.append(scene_from_columns(kind, values[0], values[1] if len(values) > 1 else None,
                                             _shared_setup(study, kind)))
        except ValueError as exc:
            raise StudyError(f"--scenes {item!r}: {exc}") from None
    if not scenes:
        raise StudyError("--scenes names no scene")
    return scenes


def _shared_setup(study, kind) -> dict | None:
    """The set-up columns shared by every curve of ``kind`` in the study, if one."""
    from .curves import setup_columns

    if study is None or study.curves is None:
        return None
    setups = {tuple(setup_columns(c.scene).items()) for c in study.curves if c.scene.kind == kind}
    return dict(setups.pop()) if len(setups) == 1 else None

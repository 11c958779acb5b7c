"""The verdict a study page opens with: a few lines a reader can act on.

Each line is (ok, text); ok False is a warning the page shows in bold.
Whether the chain converged, whether the model fits the data (the share of
data points inside their 95% posterior-predictive band, per kind), and which
of the paper's claims the model cannot reproduce come first, because a
precise answer of a model that does not fit is the worst output a study can
give.
"""
from __future__ import annotations

import numpy as np

from .page import OBSERVABLE_NOUNS, number

#: Below this share of data points inside their 95% posterior-predictive
#: band, a kind's curves are reported as not fitted: with 95% bands and
#: tens of points per curve, noise alone rarely takes the share this low.
MISFIT_COVERAGE = 0.85


def convergence(summary, converged: bool, steps: int) -> tuple[bool, str]:
    """The chain's line: converged or not, with the worst R-hat and ESS of
    the sampled parameters (``summary``: summary.csv)."""
    sampled = summary[summary.r_hat.notna()]
    worst = (f"largest R-hat {number(sampled.r_hat.max())}, smallest bulk ESS {number(sampled.ess_bulk.min())} "
             f"over {len(sampled)} parameters")
    if converged:
        return True, f"The MCMC converged in {steps:,} steps ({worst})."
    return False, (f"The MCMC did NOT converge within {steps:,} steps ({worst}): every interval on this page is "
                   "unreliable; rerun with a larger --max-steps.")


def fit(coverage) -> list[tuple[bool, str]]:
    """One line per kind: the share of its data points inside their 95%
    posterior-predictive band (``coverage``: coverage.csv), a warning below
    :data:`MISFIT_COVERAGE`."""
    lines, good = [], []
    observable = coverage["observable"] if "observable" in coverage else "mass"
    for (kind, seen), rows in coverage.assign(observable=observable).groupby(["kind", "observable"], sort=False):
        share = float(np.average(rows["inside_95%"], weights=rows.points))
        worst = rows.loc[rows["inside_95%"].idxmin()]
        what = kind if seen == "mass" else f"{kind} {OBSERVABLE_NOUNS[seen][0].replace(' ', '-')}"
        if share < MISFIT_COVERAGE:
            lines.append((False, f"The model does not fit the {what} curves: only {share:.0%} of their "
                                 f"{int(rows.points.sum())} points lie inside the 95% posterior-predictive band "
                                 f"(worst: {worst.curve}, {worst['inside_95%']:.0%}). Its intervals for {kind} "
                                 "scenes are too narrow to trust; see the residuals in calibration.html."))
        else:
            good.append(f"{what} {share:.0%}")
    if good:
        lines.insert(0, (True, "The model fits the data: the 95% posterior-predictive band holds "
                               + ", ".join(good) + " of the points."))
    return lines


def measured(table) -> list[tuple[bool, str]]:
    """The measured QoIs' line (``table``: measured_fit.csv): a warning naming each one the model does not
    reproduce (outside its 95% posterior-predictive interval, or |z| above 3), else one line that it does."""
    if table is None or table.empty:
        return []
    bad = table[table.verdict != "ok"]
    if bad.empty:
        return [(True, f"The model reproduces the {len(table)} measured QoIs: each lies inside its 95% "
                       "posterior-predictive interval (measured_fit.csv).")]
    missed = "; ".join(f"{row.label} {row.qoi} {number(row.measured)}" + (
        " (no posterior draw inside the model's domain)" if row.verdict == "outside" else
        f" against {number(row.predicted_q50)} predicted (z {row.z:+.1f})") for row in bad.itertuples())
    return [(False, f"The model does not reproduce {len(bad)} of the {len(table)} measured QoIs: {missed}. The "
                    "posterior is a compromise between them and the curves; trust neither until the physics "
                    "reproduces both (measured_fit.csv, docs/guide/measured.md).")]


def claims(table) -> list[tuple[bool, str]]:
    """The paper's claims the posterior rules out (probability < 0.05), each a warning, and those it supports."""
    rows = table[table.posterior_probability.notna()]
    lines = [(False, f"The model cannot reproduce the paper's claim {row.claim} (posterior probability "
                     f"{number(row.posterior_probability)}).") for row in rows.itertuples()
             if row.posterior_probability < 0.05]
    held = [row.claim.split(" ", 1)[0] for row in rows.itertuples() if row.posterior_probability > 0.95]
    if held:
        lines.append((True, f"The posterior supports the paper's claims {', '.join(held)} (probability > 0.95)."))
    return lines


def domain_edge(variant: str, edge: str) -> list[tuple[bool, str]]:
    """The warning that ``variant``'s posterior lies against the edge of the model's domain (``edge``:
    :func:`uq.domain_edge.describe`, runs.csv's ``domain_edge``); none for an empty ``edge``."""
    if not isinstance(edge, str) or not edge:
        return []
    return [(False, f"The posterior of {variant} lies against the edge of the model's domain: {edge}. The data "
                    "pull the model past where its physics holds, so its fit there is what the edge forces, and its "
                    "chain creeps along the edge; read its intervals as bounded by the edge, not by the data.")]


def _warned(table) -> list[str]:
    """The variants whose elpd estimate warns (compare.csv's ``warning``, read back as text or bool)."""
    return [r.variant for r in table.itertuples() if str(r.warning).lower() == "true"]


def _estimate(table) -> str:
    """How compare.csv's elpd was estimated (its ``estimate`` column; pointwise PSIS-LOO for a table without)."""
    return str(table["estimate"].iloc[0]) if "estimate" in table else "PSIS-LOO"


def comparison(table, adequacy, runs, first=None, by_curve=None) -> list[tuple[bool | None, str]]:
    """The lines of a comparison of variants: which variant the data prefer
    and by how much (``table``: compare.csv; ok only for a clear
    preference, an elpd difference above two standard errors, else None:
    neither a tick nor a warning), the estimates that cannot be trusted
    (``by_curve``: elpd_by_curve.csv), the chains that did not converge
    and the posteriors against the edge of the model's domain (``runs``:
    runs.csv), and for each variant (``first`` first) the curves
    whose surge it misses (``adequacy``: adequacy.csv)."""
    best, second = table.iloc[0], table.iloc[1]
    gap = second.elpd_diff
    clear = gap > 2 * second.dse
    lines = [(True if clear else None,
              f"The data prefer {best.variant}: its elpd ({_estimate(table)}) is {number(gap)} above "
              f"{second.variant}'s (se of the difference {number(second.dse)}"
              + ("" if clear else "; not a clear preference") + ").")]
    warned = _warned(table)
    for row in table.itertuples():
        if row.variant in warned:
            lines.append((False, f"The {_estimate(table)} of {row.variant} is unreliable: "
                                 + _unreliable(row, adequacy, by_curve) + "."))
    if by_curve is not None and warned:
        lines += reliable_ranking(by_curve, list(table.variant),
                                  refitted=not _estimate(table).lower().startswith("psis"))
    for run in runs.itertuples():
        if not run.converged:
            lines.append((False, f"The MCMC of {run.variant} did NOT converge in {run.steps:,} steps: its elpd and "
                                 "predictions are unreliable."))
        lines += domain_edge(run.variant, getattr(run, "domain_edge", ""))
    order = sorted(dict.fromkeys(adequacy.variant), key=lambda v: v != first)
    for variant, rows in ((v, adequacy[adequacy.variant == v]) for v in order):
        bad = rows[rows.verdict == "misfit"]
        if len(bad):
            lines.append((False, f"{variant} does not reproduce {len(bad)} of {len(rows)} curves: "
                                 + ", ".join(bad.curve) + "."))
        else:
            lines.append((True, f"{variant} reproduces the measured surge time and flow ratio of every curve."))
    return lines + [(None, next_step(table, adequacy, runs))]


def reliable_ranking(by_curve, ranked, refitted: bool = False) -> list[tuple[None, str]]:
    """The ranking of the variants on the curves whose estimate every variant
    can weigh (Pareto k ≤ 0.7 under each; ``by_curve``: elpd_by_curve.csv),
    and whether it is ``ranked``'s (the table's order); none if no curve is
    reliable under every variant, or every curve is.  With ``refitted`` (a
    K-fold estimate) it says that the others' held-out densities are biased
    low: the log of a mean of importance weights, whose expectation grows with
    the number of draws where a few draws carry the mean."""
    k = by_curve.pivot_table(index="curve", columns="variant", values="pareto_k")
    elpd = by_curve.pivot_table(index="curve", columns="variant", values="elpd")
    reliable = k.index[(k <= 0.7).all(axis=1)]
    if not len(reliable) or len(reliable) == len(k):
        return []
    totals = elpd.loc[reliable, ranked].sum().sort_values(ascending=False)
    order, gap = list(totals.index), number(totals.iloc[0] - totals.iloc[1])
    same = "the same order" if order == list(ranked) else "another order than the table's"
    return [(None, f"On the {len(reliable)} of {len(k)} curves that every variant's estimate can weigh (Pareto k ≤ "
                   f"0.7), the ranking is {', '.join(order)} ({same}; {order[0]} by {gap} above {order[1]})."
                   + (" Where k is far above 0.7 a held-out density is biased low (its expectation grows with the "
                      "number of draws)." if refitted else ""))]


def _unreliable(row, adequacy, by_curve) -> str:
    """Why one variant's elpd estimate warns: its refits that did not converge, and the curves whose estimate has
    Pareto k > 0.7 (elpd_by_curve.csv; pointwise, adequacy.csv's, for a table of pointwise PSIS-LOO)."""
    reasons = []
    refits = getattr(row, "refits", 0)
    if refits and row.refits_converged < refits:
        reasons.append(f"{refits - row.refits_converged} of its {refits} refits did not converge")
    if by_curve is not None:
        high = _high_k(by_curve[by_curve.variant == row.variant].rename(columns={"pareto_k": "k"}), "curves",
                       "the held-out densities of those rest on a few draws" if refits else
                       "leaving one of them out moves the posterior more than the draws can weigh")
    else:
        high = _high_k(adequacy[adequacy.variant == row.variant].rename(columns={"pareto_k_max": "k"}),
                       "curves hold points that", "leaving one of them out moves the posterior more than the "
                                                  "draws can weigh")
    return "; ".join(reasons + ([high] if high else [])) or "its estimate warns"


def _high_k(rows, whose: str, why: str) -> str:
    """Which of ``rows`` (curve, k) have Pareto k above 0.7, and the largest; "" if none."""
    high = rows[rows.k > 0.7].sort_values("k", ascending=False)
    if not len(high):
        return ""
    top = high.iloc[0]
    return (f"{len(high)} of {len(rows)} {whose} have Pareto k > 0.7 (the largest {top.k:.2f}, {top.curve}); "
            f"{why}")


def next_step(table, adequacy, runs) -> str:
    """What to do next after a comparison (the last line of its verdict):
    first make every chain converge, then make the elpd estimate
    trustworthy, then act on the preference and the misfits."""
    unconverged = [r.variant for r in runs.itertuples() if not r.converged]
    if unconverged:
        return (f"Next: rerun with a larger --max-steps (or a smaller --min-ess, at the cost of noisier intervals): "
                f"the chains of {', '.join(unconverged)} have not converged, and nothing above can be trusted yet.")
    misfit = {v: set(rows.curve[rows.verdict == "misfit"]) for v, rows in adequacy.groupby("variant", sort=False)}
    best, second = table.iloc[0], table.iloc[1]
    clear = second.elpd_diff > 2 * second.dse
    unreliable = _warned(table)
    if unreliable:
        estimate = _estimate(table)
        if estimate.lower().startswith("psis"):
            fix = "rerun with --folds 5, which refits each variant without each fold of scenes (Pareto k above 0.7)"
        elif any(getattr(r, "refits", 0) and r.refits_converged < r.refits for r in table.itertuples()):
            fix = "rerun with a larger --max-steps, so that every refit converges"
        else:
            fix = "collect more curves at the scenes of the curves with high Pareto k (their own parameters are poorly predicted)"
        return f"Next: {fix} before acting on the ranking: the {estimate} of {', '.join(unreliable)} is unreliable."
    if all(misfit.values()):
        everywhere = set.intersection(*misfit.values())
        return ("Next: no variant reproduces every curve" + (f" ({', '.join(sorted(everywhere))} defeats them all)"
                                                             if everywhere else "")
                + "; the physics misses something at those scenes: predictions there are not to be trusted.")
    if not misfit.get("paper", {"?"}) and not (clear and best.variant != "paper"):
        return ("Next: nothing; the paper's physics suffices here (it reproduces every curve and no variant is "
                "clearly better).")
    if clear and not misfit[best.variant]:
        return (f"Next: use {best.variant} (--variant {best.variant}): it is clearly preferred and reproduces every "
                "curve.")
    good = [v for v, curves in misfit.items() if not curves]
    return (f"Next: collect curves at the scenes where the variants disagree (the misfits above): {', '.join(good)} "
            "reproduce every curve, but the data do not yet tell them apart.")

"""The posterior-fit report: traces, a corner plot, prior against posterior
marginals, every curve with its posterior band, and residuals."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from silo_uq import model

from .figures import subplots, suptitle
from .sensitivity import PARAM_LABELS

LABELS = PARAM_LABELS | {f"sigma_{k}": f"σ {k} [g]" for k in model.KINDS} | {
    f"sigma_flow_{k}": f"σ Q {k} [g/s]" for k in model.KINDS} | {
    f"sigma_level_{k}": f"σ level {k} [cm]" for k in model.KINDS} | {
    f"tcorr_{k}": f"tcorr {k} [s]" for k in model.KINDS} | {"phi_mu": "φ mean of fills", "phi_sd": "φ spread of fills"}


def trace_plot(names, samples, ax=None):
    """Each parameter's walkers against draw (left) and its marginal (right);
    ``ax``: (parameters, 2) axes.  The Figure."""
    k = len(names)
    fig, axes, new = subplots(ax, k, 2, figsize=(11, 1.35 * k + 0.6), gridspec_kw={"width_ratios": [4, 1]})
    for j, name in enumerate(names):
        x = samples[:, :, j]
        axes[j, 0].plot(x, lw=0.4, alpha=0.5)
        axes[j, 0].set_ylabel(LABELS.get(name, name), fontsize=8)
        axes[j, 1].hist(x.ravel(), bins=40, color="C0", orientation="horizontal")
        axes[j, 1].set_yticks([])
        axes[j, 1].set_xticks([])
        axes[j, 0].tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("kept draw (after burn-in and thinning)")
    axes[-1, 1].set_xlabel("marginal (count)", fontsize=8)
    axes[0, 0].set_title("Traces of every walker")
    if new:
        fig.subplots_adjust(left=0.09, right=0.99, top=0.96, bottom=0.05, hspace=0.35, wspace=0.02)
    return fig


def corner_plot(names, samples, ax=None, max_points=3000):
    """Pairwise scatter and marginals of the physical parameters, with the
    posterior correlation in each panel (the trade-offs the data leave);
    ``ax``: (k, k) axes, k the physical parameters.  The Figure."""
    from silo_uq import model

    physical = model.registry.parameter_limits()
    keep = [j for j, n in enumerate(names) if n in physical]
    flat = samples.reshape(-1, samples.shape[2])[:, keep]
    rng = np.random.default_rng(0)
    flat_small = flat[rng.permutation(flat.shape[0])[:max_points]]
    corr = np.atleast_2d(np.corrcoef(flat, rowvar=False))  # (k, k), k = 1 too
    k = len(keep)
    side = max(4.0, 1.7 * k + 0.5)
    fig, axes, new = subplots(ax, k, k, figsize=(side, side))
    for a in range(k):
        for b in range(k):
            ax = axes[a, b]
            if b > a:
                ax.set_visible(False)
                continue
            if a == b:
                ax.hist(flat[:, a], bins=40, color="C0")
                ax.set_yticks([])
            else:
                ax.scatter(flat_small[:, b], flat_small[:, a], s=1, alpha=0.3, color="C0", rasterized=True)
                ax.text(0.04, 0.9, f"r={corr[a, b]:+.2f}", transform=ax.transAxes, fontsize=7,
                        color="C3" if abs(corr[a, b]) > 0.5 else "0.3")
            ax.tick_params(labelsize=5)
            if a == k - 1:
                ax.set_xlabel(LABELS.get(names[keep[b]], names[keep[b]]), fontsize=8)
            else:
                ax.set_xticklabels([])
            if b == 0 and a > 0:
                ax.set_ylabel(LABELS.get(names[keep[a]], names[keep[a]]), fontsize=8)
            elif b > 0:
                ax.set_yticklabels([])
    if new:
        suptitle(fig, "Posterior of the physical parameters (r: posterior correlation)")
        fig.set_layout_engine("constrained", h_pad=0.02, w_pad=0.02, hspace=0.0, wspace=0.0)
    return fig


def prior_posterior_plot(names, samples, priors, ax=None):
    """Each parameter's prior density (line) and posterior histogram;
    ``ax``: (⌈parameters/3⌉, 3) axes.  The Figure."""
    k = len(names)
    cols = 3
    rows = int(np.ceil(k / cols))
    fig, axes, new = subplots(ax, rows, cols, figsize=(11, 2.4 * rows + 0.5))
    for ax, j in zip(axes.flat, range(k)):
        name = names[j]
        x = samples[:, :, j].ravel()
        prior = priors.free[name]
        lo, hi = prior.ppf(0.005), prior.ppf(0.995)
        lo, hi = min(lo, x.min()), max(hi, x.max())
        grid = np.linspace(lo, hi, 400)
        ax.hist(x, bins=60, density=True, color="C0", alpha=0.7, label="posterior")
        ax2 = ax.twinx()
        ax2.plot(grid, np.exp(prior.logpdf(grid)), color="C1", label="prior")
        ax2.set_yticks([])
        ax.set_yticks([])
        ratio = x.std() / prior.frozen.std()
        ax.set_title(f"{LABELS.get(name, name)}: posterior sd = {ratio:.2g} x prior sd", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[k:]:
        ax.set_visible(False)
    handles = [plt.Line2D([], [], color="C0", lw=6, alpha=0.7), plt.Line2D([], [], color="C1")]
    if new:
        fig.legend(handles, ["posterior (histogram)", "prior (density, own scale)"], loc="upper right", fontsize=8)
        fig.subplots_adjust(left=0.03, right=0.98, top=0.9, bottom=0.07, hspace=0.55, wspace=0.08)
    return fig


def per_curve_plot(names, samples, ax=None):
    """Each curve's own parameters (t0, φ per fill): posterior median and
    95% interval per curve, one panel per parameter (``ax``: one axes each).
    The Figure."""
    families = {}
    for j, name in enumerate(names):
        base, bracket, rest = name.partition("[")
        if bracket:
            families.setdefault(base, []).append((rest[:-1], j))
    fig, axes, new = subplots(ax, 1, len(families), figsize=(4.2 * len(families) + 1.5,
                                                             0.16 * max(len(m) for m in families.values()) + 1.2))
    for ax, (family, members) in zip(axes[0], families.items()):
        x = np.array([np.quantile(samples[:, :, j], [0.025, 0.5, 0.975]) for _, j in members])
        y = np.arange(len(members))[::-1]
        ax.errorbar(x[:, 1], y, xerr=[x[:, 1] - x[:, 0], x[:, 2] - x[:, 1]], fmt="o", ms=3, color="C0", lw=1)
        ax.set_yticks(y)
        ax.set_yticklabels([cid for cid, _ in members], fontsize=6)
        ax.set_xlabel(LABELS.get(family, family) + (" [s] (data time of the opening)" if family == "t0" else ""),
                      fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
        ax.grid(alpha=0.3, axis="x")
    if new:
        suptitle(fig, "Each curve's own parameters: posterior median and 95% interval")
        fig.tight_layout()
    return fig


def fit_panels(curves, params, points: int = 120):
    """(title, t, reading as mass [kg], t_grid, median, lo, hi) of each curve
    as the gauge reads it (its own t0, φ and tare): the data, and the
    posterior median and 95% band of the model on a grid over the data."""
    from silo_uq.uq.likelihood import mass_as_read
    from silo_uq.uq.propagation import mass_bands

    grids = [np.linspace(min(0.0, c.time.min()), 1.05 * c.time.max(), points) for c in curves]
    bands = mass_bands(curves, params, grids)
    return [(c.id, c.time, mass_as_read(c, params), grid, band[1], band[0], band[2])
            for c, grid, band in zip(curves, grids, bands)]


#: How each observable is drawn: the factor from SI and the axis label.
SHOWN = {"mass": (1e3, "M [g]"), "flow_rate": (1e3, "Q [g/s]"), "level_liquid": (1e2, "h_l [cm]"),
         "level_grains": (1e2, "h_s [cm]")}


def observable_panels(curves, params, name, points: int = 120):
    """(title, t, data [SI], t_grid, median, lo, hi) of each timed curve that
    observes ``name`` (flow_rate, level_liquid, level_grains): the readings,
    the posterior median of the model's own (its t0 and φ included) and the
    95% posterior-predictive band of a new reading (model and the
    observable's noise) on a grid over the data."""
    from silo_uq.uq.likelihood import simulate_curves
    from silo_uq.uq.observables import OTHERS

    chosen = [c for c in curves if name in c.observables and not c.steady]
    grids = [np.linspace(min(0.0, c.time.min()), 1.05 * c.time.max(), points) for c in chosen]
    rng = np.random.default_rng(0)
    panels = []
    for c, grid, r in zip(chosen, grids, simulate_curves(chosen, params, grids)):
        rows, data, own_sd = c.observed(name)
        sd = OTHERS[name].noise_sd(c.scene.kind, params, np.nanmedian(own_sd) if np.isfinite(own_sd).any() else np.nan)
        reading = getattr(r, name) + rng.standard_normal(getattr(r, name).shape) * sd  # a new reading
        med = np.nanquantile(getattr(r, name), 0.5, axis=0)
        lo, hi = np.nanquantile(reading, (0.025, 0.975), axis=0)
        panels.append((c.id, c.time[rows], data, grid, med, lo, hi))
    return panels


def observable_residuals(curves, params, name):
    """(title, t, reading minus the posterior median, σ) of each timed curve
    that observes ``name``, in the units :data:`SHOWN` draws it in (σ: the
    median of the observable's noise draws, or of the rows' own sd)."""
    from silo_uq.uq.likelihood import simulate_curves
    from silo_uq.uq.observables import OTHERS

    scale = SHOWN[name][0]
    chosen = [c for c in curves if name in c.observables and not c.steady]
    times = [c.time[c.observed(name)[0]] for c in chosen]
    out = []
    for c, t, r in zip(chosen, times, simulate_curves(chosen, params, times)):
        _, data, own_sd = c.observed(name)
        sd = float(np.nanmedian(OTHERS[name].noise_sd(c.scene.kind, params, own_sd)))
        out.append((c.id, t, scale * (data - np.nanmedian(getattr(r, name), axis=0)), scale * sd))
    return out


def draw_fit(ax, title, t, m, grid, med, lo, hi, scale: float = 1e3, band: str = "95% band"):
    """One panel of :func:`fit_panels` on ``ax`` (values times ``scale``: SI to g, g/s or cm; ``band``
    names the band in the legend); the axes."""
    ax.fill_between(grid, scale * lo, scale * hi, color="C1", alpha=0.35, lw=0, label=band)
    ax.plot(grid, scale * med, color="C1", lw=1, label="posterior median")
    ax.plot(t, scale * m, ".", ms=3, color="k", label="data")
    ax.set_title(title, fontsize=8)
    ax.grid(alpha=0.3)
    return ax


def fit_plot(kind, panels, ax=None, observable: str = "mass"):
    """Data, posterior median and 95% band of what was observed for every
    curve of a kind (``panels``: :func:`fit_panels` for the mass as the
    gauge reads it, :func:`observable_panels` for a flow rate or a level;
    ``ax``: (⌈panels/c⌉, c) axes, c = min(4, panels)).  The Figure."""
    scale, label = SHOWN[observable]
    cols = min(4, len(panels))
    rows = int(np.ceil(len(panels) / cols))
    fig, axes, new = subplots(ax, rows, cols, figsize=(3.0 * cols + 0.6, 2.3 * rows + 0.9))
    for ax, panel in zip(axes.flat, panels):
        draw_fit(ax, *panel, scale=scale,
                 band="95% band" if observable == "mass" else "95% of a new reading").tick_params(labelsize=7)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=6)
    axes[0, 0].set_ylabel(label)
    if new:  # the constrained layout keeps the title clear of the panels' titles
        symbol = label.split(" ")[0]
        suptitle(fig, f"Posterior fits, {kind} curves: {symbol}(t) {label.split(' ')[1]} against t [s]")
        fig.set_layout_engine("constrained")
    return fig


def residual_plot(kind, panels, ax=None, observable: str = "mass"):
    """Data minus posterior median for every curve of a kind (in g for the
    mass, else in :data:`SHOWN`'s unit of ``observable``), with the fitted
    noise level as a band (``ax``: (⌈panels/c⌉, c) axes, c = min(4, panels)).  The Figure."""
    cols = min(4, len(panels))
    rows = int(np.ceil(len(panels) / cols))
    fig, axes, new = subplots(ax, rows, cols, figsize=(3.0 * cols + 0.6, 1.8 * rows + 0.9), sharey=True)
    for ax, (title, t, residual, sigma) in zip(axes.flat, panels):
        ax.axhspan(-2 * sigma, 2 * sigma, color="0.85", lw=0)
        ax.axhline(0, color="0.5", lw=0.8)
        ax.plot(t, residual, ".", ms=3, color="k")
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    symbol, unit = SHOWN[observable][1].split(" ")
    axes[0, 0].set_ylabel(f"residual {unit}")
    if new:
        suptitle(fig, f"Residuals of {symbol}, {kind} curves (grey: +/- 2 sigma of the fitted noise)")
        fig.set_layout_engine("constrained")
    return fig

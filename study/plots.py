"""Figures in the style of S. Luding, C. R. Physique 3 (2002) 153-161, Figs. 1, 2, 4, 5 and 6.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot (no global state,
Agg canvas), so it works on cluster nodes without a display; ``save(fig, path)`` writes a PNG.
Inputs are the computed analysis objects of :mod:`study.analysis`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from solver.atomic import atomic_path

#: Collision-rate colour scale of Fig. 1: blue ~ 10 s^-1, green-yellow ~ 50 s^-1, red ~ 250 s^-1.
RATE_RANGE = (10.0, 250.0)
DPI = 130


def figure(ncols: int, nrows: int = 1, width: float = 4.6, height: float = 3.6):
    """A figure (Agg canvas, constrained layout) with an nrows x ncols array of axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def save(fig, path) -> Path:
    """Write ``fig`` as PNG to ``path``, atomically (parent directories are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    return path


def case_label(case: dict, varying: set | None = None) -> str:
    """Legend label of a case: r always, N and nu only when they vary between cases."""
    sym = {"restitution": "r", "n_particles": "N", "packing_fraction": r"$\nu$"}
    parts = []
    for k, v in case.items():
        if k == "restitution" or varying is None or k in varying:
            parts.append(f"{sym.get(k, k)} = {v:g}")
    return ", ".join(parts)


def varying(cases: list[dict]) -> set:
    """The case keys whose values differ between the cases (they go into the legend labels)."""
    return {k for k in (cases[0] if cases else {}) if len({c[k] for c in cases}) > 1}


def colours(n: int):
    """n colours of the project's sequential palette (viridis, without its light end)."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(x) for x in np.linspace(0.0, 0.85, max(n, 1))]


def positive(tau, *ys):
    """Mask of the points a log-log plot can show: tau > 0 and every y finite."""
    ok = tau > 0
    for y in ys:
        ok &= np.isfinite(y)
    return ok


def plot_energy(haff) -> Figure:  # noqa: F821
    """Fig. 2: E(tau) log-log with Haff's law (left); t_E(0)/t_n with sqrt(E_Haff) (right)."""
    fig, ax = figure(2)
    cases = haff.cases
    var = varying(cases)
    tau = None
    for (case, d), col in zip(haff.per_case, colours(len(cases))):
        tau = d["tau"].values
        E, s = d["energy_mean"].values, d["energy_sem"].values
        ok = positive(tau, E)
        lab = case_label(case, var)
        ax[0, 0].plot(tau[ok], E[ok], "-", color=col, label=lab)
        ax[0, 0].fill_between(tau[ok], (E - s)[ok], (E + s)[ok], color=col, alpha=0.25, lw=0)
        dep = float(d["departure_tau"])
        if math.isfinite(dep):
            ax[0, 0].plot(
                [dep], [np.interp(math.log(dep), np.log(tau[ok]), E[ok])], "o", color=col, mfc="none"
            )
        if "rate_mean" in d:
            R, Rs = d["rate_mean"].values, d["rate_sem"].values
            ok = positive(tau, R)
            ax[0, 1].plot(tau[ok], R[ok], "-", color=col, label=lab)
            ax[0, 1].fill_between(tau[ok], (R - Rs)[ok], (R + Rs)[ok], color=col, alpha=0.25, lw=0)
    if tau is not None:
        t = tau[tau > 0]
        ax[0, 0].plot(t, 1.0 / (1.0 + t) ** 2, ":", color="k", label=r"Eq. (3): $(1+\tau)^{-2}$")
        ax[0, 1].plot(
            t, 1.0 / (1.0 + t), "-", color="k", lw=1.0, label=r"$\sqrt{E_\mathrm{Haff}} = (1+\tau)^{-1}$"
        )
    ax[0, 0].set(
        xscale="log",
        yscale="log",
        xlabel=r"$\tau$",
        ylabel=r"$E = K(t)/K(0)$",
        title="energy (circles: departure from Haff)",
    )
    ax[0, 1].set(
        xscale="log",
        yscale="log",
        xlabel=r"$\tau$",
        ylabel=r"$t_E(0)/t_n$",
        title="normalised collision rate",
    )
    for a in ax[0]:
        a.legend(fontsize="small")
        a.grid(True, which="major", alpha=0.3)
    return fig


def plot_clusters(growth) -> Figure:  # noqa: F821
    """Fig. 5: mean cluster size <M> (left) and largest cluster M_max (right) against tau."""
    fig, ax = figure(2)
    cases = growth.cases
    var = varying(cases)
    for (case, d), col in zip(growth.per_case, colours(len(cases))):
        tau = d["tau"].values
        for a, short in zip(ax[0], ("mean", "max")):
            m, s = d[f"{short}_size"].values, d[f"{short}_size_sem"].values
            ok = positive(tau, m)
            a.plot(tau[ok], m[ok], "-", color=col, label=case_label(case, var))
            a.fill_between(tau[ok], np.maximum(m - s, 1e-3)[ok], (m + s)[ok], color=col, alpha=0.25, lw=0)
    ax[0, 0].set(ylabel=r"$\langle M\rangle$ (number average)", title="mean cluster size")
    ax[0, 1].set(ylabel=r"$M_\mathrm{max}$", title="largest cluster")
    for a in ax[0]:
        lo, hi = a.dataLim.intervaly
        # log axes only where the data span a decade; small ranges read better linearly
        a.set(xscale="log", yscale="log" if hi > 10 * max(lo, 1e-12) else "linear", xlabel=r"$\tau$")
        a.legend(fontsize="small")
        a.grid(True, which="major", alpha=0.3)
    return fig


def plot_pair_correlation(pc) -> Figure:  # noqa: F821
    """Fig. 4: ensemble-mean g(r/d) at the chosen tau, one panel per case; dotted lines at the peaks of
    triangular order (1, sqrt(3), 2) for disks, and for spheres (``pc.dimension == 3``) at the fcc peaks
    (1, sqrt(2), sqrt(3), 2; dotted) and the peaks of hcp only (sqrt(8/3), sqrt(11/3); dash-dot)."""
    from study.analysis.dimension import FCC_PEAKS, HCP_PEAKS

    dim = int(getattr(pc, "dimension", 2))
    items = pc.per_case
    n = len(items)
    ncols = min(n, 3)
    nrows = int(math.ceil(n / ncols))
    fig, ax = figure(ncols, nrows)
    var = varying(pc.cases)
    for i, (case, d) in enumerate(items):
        a = ax[i // ncols, i % ncols]
        sep = d["separation"].values
        taus = d["g_tau"].values
        for k, col in enumerate(colours(taus.size)):
            a.plot(sep, d["g_mean"].values[k], "-", color=col, lw=1.0, label=rf"$\tau$ = {taus[k]:.3g}")
        if dim == 3:
            for x in FCC_PEAKS:
                a.axvline(x, color="0.6", ls=":", lw=0.8)
            for x in sorted(set(HCP_PEAKS) - set(FCC_PEAKS)):
                a.axvline(x, color="0.6", ls="-.", lw=0.8)
        else:
            for x in (1.0, math.sqrt(3.0), 2.0):
                a.axvline(x, color="0.6", ls=":", lw=0.8)
        a.set(xlabel=r"$r/d$", ylabel=r"$g(r/d)$", title=case_label(case, var))
        a.legend(fontsize="small")
    for j in range(n, nrows * ncols):
        ax[j // ncols, j % ncols].set_visible(False)
    return fig


def _pc_model_densities(edges, lam, chi, s, c0):
    """Model P(C) per unit C on the bins ``edges``: the bin probability (summed exactly over the bin's
    integers) / bin width, for Poisson, Eq. (5) and the free power law (NaN where a model is absent)."""
    from study.likelihood import free_power_law_bin_logprob, poisson_bin_logprob, power_law_bin_logprob

    w = np.diff(edges)
    out = {}
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for key, ok, fn in (
            ("poisson", lam > 0, lambda: poisson_bin_logprob(edges, lam)),
            ("power", chi > 0, lambda: power_law_bin_logprob(edges, chi)),
            ("free", s > 1 and c0 > 0, lambda: free_power_law_bin_logprob(edges, s, c0)),
        ):
            out[key] = np.exp(fn()) / w if ok else np.full(w.size, np.nan)
    return out


def plot_collision_counts(ccd, case: dict) -> Figure:  # noqa: F821
    """Fig. 6: P(C) per unit C (fraction per bin / bin width) against the collision rate C/dt at
    chosen tau, semi-log (left, with C = 0) and log-log (right, the tail), with Poisson (Eq. (4),
    sign fixed; dashed), Eq. (5) (dotted) and the free power law (C + c0)^-s (dash-dot), each as its
    bin probability / bin width on the same bins. Every occupied bin is drawn; an overflow bin
    (no width) is given by its fraction in the legend."""
    from study.analysis.collision_counts import bin_centres

    d = {tuple(c.items()): x for c, x in ccd.per_case}[tuple(case.items())]
    edges = ccd.edges
    closed = np.isfinite(edges[1:])
    centre = bin_centres(edges)
    fig, ax = figure(2, width=5.2, height=4.0)
    idx = ccd.plot_tau_index
    tau = d["tau"].values
    xmax, ylo = 0.0, 1.0
    for k, col in zip(idx, colours(len(idx))):
        dens = d["density"].values[k]
        dt = float(d["dt"].values[k])
        lam, chi, s, c0 = (
            float(d[v].values[k]) for v in ("mean_count", "chi", "free_exponent", "free_offset")
        )
        ok = closed & (dens > 0)
        if not (dt > 0 and ok.any()):
            continue
        top = int(np.flatnonzero(ok)[-1])
        # models over the data's range and a little beyond it (factor 2 in C)
        upto = closed & (edges[:-1] <= 2.0 * edges[top + 1] + 2.0)
        models = _pc_model_densities(edges[: int(np.flatnonzero(upto)[-1]) + 2], lam, chi, s, c0)
        xm = centre[upto] / dt
        xmax = max(xmax, 1.05 * centre[top] / dt)
        ylo = min(ylo, float(np.min(dens[ok])))
        label = rf"$\tau$ = {tau[k]:.3g}"
        if ccd.has_overflow:
            label += f" (overflow {float(d['P'].values[k, -1]):.1e})"
        for a, c_min in zip(ax[0], (0, 1)):  # C = 0 has no place on the log-log axes
            sel = ok & (centre >= c_min)
            a.plot(centre[sel] / dt, dens[sel], "o", ms=2.5, color=col, label=label)
            msel = centre[upto] >= c_min
            for key, ls, lw in (("poisson", "--", 0.9), ("power", ":", 1.3), ("free", "-.", 0.8)):
                y = models[key]
                a.plot(xm[msel], np.where(y[msel] > 0, y[msel], np.nan), ls, color=col, lw=lw)
    if xmax > 0:
        ax[0, 0].set_xlim(0, xmax)
    ax[0, 0].set(yscale="log", title="semi-log (all bins)")
    ax[0, 1].set(xscale="log", yscale="log", title="log-log (C >= 1): the tail")
    for a in ax[0]:
        a.set(xlabel=r"$t_n^{-1} = C/\Delta t$  (s$^{-1}$)", ylabel=r"$P(C)$ per unit $C$")
        a.set_ylim(0.3 * ylo, 1.5)
        a.grid(True, which="major", alpha=0.3)
    ax[0, 0].legend(
        fontsize="x-small",
        title="dashed: Poisson, dotted: Eq. (5),\ndash-dot: $(C + c_0)^{-s}$",
        title_fontsize="x-small",
    )
    fig.suptitle(case_label(case))
    return fig


def plot_snapshots(taus, xs, ys, rates, box_length: float, diameter: float, title: str = "") -> Figure:  # noqa: F821
    """Fig. 1: disks at their true size coloured by per-particle collision rate (log colour scale
    from 10 to 250 s^-1, jet colours as the paper; grey: no rate)."""
    from matplotlib import colormaps
    from matplotlib.collections import EllipseCollection
    from matplotlib.colors import LogNorm

    n = len(taus)
    ncols = n if n <= 4 else int(math.ceil(n / 2))
    nrows = int(math.ceil(n / ncols))
    fig, ax = figure(ncols, nrows, width=3.8, height=3.6)
    cmap = colormaps["jet"].with_extremes(under="navy", over="darkred", bad="0.7")
    norm = LogNorm(*RATE_RANGE)
    coll = None
    for i in range(n):
        a = ax[i // ncols, i % ncols]
        x, y, r = (np.asarray(v, dtype=float) for v in (xs[i], ys[i], rates[i]))
        ok = np.isfinite(x) & np.isfinite(y)
        r = np.where(r > 0, r, RATE_RANGE[0] * 1e-3)  # no collision: the "under" colour
        dd = np.full(ok.sum(), diameter)
        coll = EllipseCollection(
            dd,
            dd,
            np.zeros(ok.sum()),
            units="xy",
            offsets=np.column_stack([x[ok], y[ok]]),
            offset_transform=a.transData,
            cmap=cmap,
            norm=norm,
            linewidths=0,
        )
        coll.set_array(np.ma.masked_invalid(r[ok]))
        a.add_collection(coll)
        a.set(
            xlim=(0, box_length),
            ylim=(0, box_length),
            aspect="equal",
            xticks=[],
            yticks=[],
            title=rf"$\tau$ = {taus[i]:.3g}",
        )
    for j in range(n, nrows * ncols):
        ax[j // ncols, j % ncols].set_visible(False)
    if coll is not None:
        fig.colorbar(
            coll,
            ax=ax.ravel().tolist(),
            shrink=0.8,
            extend="both",
            label=r"collision rate $t_n^{-1}$ (s$^{-1}$)",
        )
    if title:
        fig.suptitle(title)
    return fig


def plot_snapshots3d(
    taus,
    xs,
    ys,
    zs,
    rates,
    box_length: float,
    diameter: float,
    slab: float | None = None,
    title: str = "",
    rate_range: tuple[float, float] | None = None,
) -> Figure:  # noqa: F821
    """Fig. 1 for spheres: per tau (columns) a slab (top: the spheres with ``|z - L/2| < slab/2``, drawn
    at their true diameter, seen along z) and the projection of all spheres onto the x-y plane (bottom:
    points); colour: the collision rate on a log scale ``rate_range`` (default that of the 2D figure);
    grey: no rate. ``slab`` defaults to 2 diameters."""
    from matplotlib import colormaps
    from matplotlib.collections import EllipseCollection
    from matplotlib.colors import LogNorm

    n = len(taus)
    slab = 2.0 * diameter if slab is None else float(slab)
    fig, ax = figure(n, 2, width=3.4, height=3.4)
    cmap = colormaps["jet"].with_extremes(under="navy", over="darkred", bad="0.7")
    lo_hi = RATE_RANGE if rate_range is None else rate_range
    norm = LogNorm(*lo_hi)
    coll = None
    for i in range(n):
        x, y, z, r = (np.asarray(v, dtype=float) for v in (xs[i], ys[i], zs[i], rates[i]))
        ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        r = np.where(r > 0, r, lo_hi[0] * 1e-3)
        top, bot = ax[0, i], ax[1, i]
        sel = ok & (np.abs(z - 0.5 * box_length) < 0.5 * slab)
        dd = np.full(sel.sum(), diameter)
        coll = EllipseCollection(
            dd,
            dd,
            np.zeros(sel.sum()),
            units="xy",
            offsets=np.column_stack([x[sel], y[sel]]),
            offset_transform=top.transData,
            cmap=cmap,
            norm=norm,
            linewidths=0,
        )
        coll.set_array(np.ma.masked_invalid(r[sel]))
        top.add_collection(coll)
        half = 0.5 * slab / diameter
        top.set_title(rf"$\tau$ = {taus[i]:.3g}: slab $|z - L/2| < {half:.3g}\,d$", fontsize="small")
        order = np.argsort(z[ok])  # the spheres on top (large z) drawn last
        bot.scatter(
            x[ok][order],
            y[ok][order],
            c=np.ma.masked_invalid(r[ok][order]),
            s=float(np.clip(3e4 / max(1, int(ok.sum())), 0.3, 4.0)),
            cmap=cmap,
            norm=norm,
            linewidths=0,
            rasterized=True,
        )
        bot.set_title(f"projection of all {int(ok.sum())} spheres", fontsize="small")
        for a in (top, bot):
            a.set(xlim=(0, box_length), ylim=(0, box_length), aspect="equal", xticks=[], yticks=[])
    if coll is not None:
        fig.colorbar(
            coll,
            ax=ax.ravel().tolist(),
            shrink=0.8,
            extend="both",
            label=r"collision rate $t_n^{-1}$ (s$^{-1}$)",
        )
    if title:
        fig.suptitle(title)
    return fig

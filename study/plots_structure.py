"""Figures of the structure and flow analyses (issue 11): flow against thermal energy, shear and sound
spectra with the critical wavenumber, cluster sizes (weight and number averages, n(M)), the
bond-orientational order psi6, and snapshots coloured by |psi6| or of the coarse-grained velocity field.

Same conventions as :mod:`study.plots`: every function returns a :class:`matplotlib.figure.Figure`
without pyplot; ``study.plots.save(fig, path)`` writes it.
"""

from __future__ import annotations

import math

import numpy as np

from study.plots import case_label, colours, figure, positive, varying


def _band(a, x, m, s, col, label=None, style="-", floor=None):
    ok = positive(x, m)
    a.plot(x[ok], m[ok], style, color=col, label=label)
    if s is not None:
        lo = m - s if floor is None else np.maximum(m - s, floor)
        ok &= np.isfinite(s)
        a.fill_between(x[ok], lo[ok], (m + s)[ok], color=col, alpha=0.25, lw=0)


def plot_flow_energy(flow) -> Figure:  # noqa: F821
    """Left: E, flow and thermal energy against tau with Haff's law (bands: standard error over
    seeds). Right: ``<E>/E_Haff - 1``, ``flow/E_Haff`` and ``thermal/E_Haff - 1`` (circles: the Haff
    departure)."""
    fig, ax = figure(2, width=5.2)
    var = varying(flow.cases)
    tau = None
    for (case, d), col in zip(flow.per_case, colours(len(flow.cases))):
        tau = d["tau"].values
        lab = case_label(case, var)
        ax[0, 0].plot(tau, d["energy_mean"].values, "-", color=col, lw=1.0, label=f"E, {lab}")
        _band(ax[0, 0], tau, d["thermal_mean"].values, d["thermal_sem"].values, col, style="--")
        _band(ax[0, 0], tau, d["flow_mean"].values, d["flow_sem"].values, col, style=":", floor=1e-12)
        for v, style in (("excess", "-"), ("flow_over_haff", ":"), ("thermal_excess", "--")):
            y = d[v].values
            ok = (tau > 0) & np.isfinite(y)
            ax[0, 1].plot(tau[ok], y[ok], style, color=col, label=lab if v == "excess" else None)
        dep = float(d["departure_tau"])
        if math.isfinite(dep):
            for v in ("excess", "flow_over_haff"):
                y = d[v].values
                ok = (tau > 0) & np.isfinite(y)
                ax[0, 1].plot(
                    [dep], [np.interp(math.log(dep), np.log(tau[ok]), y[ok])], "o", color=col, mfc="none"
                )
    if tau is not None:
        t = tau[tau > 0]
        ax[0, 0].plot(
            t, 1.0 / (1.0 + t) ** 2, "-", color="k", lw=0.8, alpha=0.6, label=r"Haff $(1+\tau)^{-2}$"
        )
    ax[0, 0].set(
        xscale="log",
        yscale="log",
        xlabel=r"$\tau$",
        ylabel=r"energy / $K(0)$",
        title="solid: E, dashed: thermal, dotted: flow",
    )
    lo, hi = ax[0, 0].get_ylim()
    ax[0, 0].set_ylim(max(lo, 1e-6), hi)
    ax[0, 1].axhline(0.0, color="0.5", lw=0.8)
    ax[0, 1].set(
        xscale="log",
        xlabel=r"$\tau$",
        ylabel=r"relative to $E_\mathrm{Haff}$",
        title=r"solid: $E/E_\mathrm{Haff}-1$, dotted: flow$/E_\mathrm{Haff}$, "
        r"dashed: thermal$/E_\mathrm{Haff}-1$",
    )
    ax[0, 1].title.set_fontsize("small")
    ax[0, 1].set_ylim(-0.1, 0.4)  # the early departure (a few per cent) is the question here
    for a in ax[0]:
        a.legend(fontsize="x-small")
        a.grid(True, which="major", alpha=0.3)
    return fig


def plot_spectra(flow) -> Figure:  # noqa: F821
    """Shear (top) and sound (bottom) spectra in units of equipartition (1: no flow) against k d at the
    spectrum taus, one column per case, with the critical wavenumber k_c of the shear instability
    (vertical line: shear modes left of it grow)."""
    from matplotlib.ticker import NullFormatter

    items = flow.per_case
    fig, ax = figure(len(items), 2, width=4.2, height=3.3)
    var = varying(flow.cases)
    for i, (case, d) in enumerate(items):
        k = d["wavenumber"].values
        taus = d["flow_tau"].values
        kc = float(d["critical_wavenumber"])
        for row, v, what in (
            (0, "transverse_equipartition", "shear"),
            (1, "longitudinal_equipartition", "sound"),
        ):
            a = ax[row, i]
            for j, col in enumerate(colours(taus.size)):
                y = d[v].values[j]
                ok = np.isfinite(y) & (y > 0)
                a.plot(k[ok], y[ok], "-", color=col, lw=1.0, label=rf"$\tau$ = {taus[j]:.3g}")
            a.axhline(1.0, color="0.5", lw=0.8, ls=":")
            if kc > 0:
                a.axvline(kc, color="crimson", lw=1.0, ls="--", label=rf"$k_c d$ = {kc:.3g}")
            a.set(
                xscale="log",
                yscale="log",
                xlabel=r"$k d$",
                ylabel=f"{what} mode energy / equipartition",
                title=f"{what}: {case_label(case, var)}",
            )
            a.xaxis.set_minor_formatter(NullFormatter())  # a decade or less: minor labels collide
            a.grid(True, which="major", alpha=0.3)
            a.legend(fontsize="x-small")
    return fig


def plot_cluster_sizes(sizes, growth=None) -> Figure:  # noqa: F821
    """Left: weight-average M_w (solid) beside the number average <M> (dashed, from ``growth``, a
    computed :class:`ClusterGrowth`) against tau; then one panel per case with n(M) at the size taus
    (log-binned, clusters per integer size)."""
    items = sizes.per_case
    fig, ax = figure(1 + len(items), width=4.2)
    var = varying(sizes.cases)
    number = {} if growth is None else {tuple(c.items()): x for c, x in growth.per_case}
    for (case, d), col in zip(items, colours(len(items))):
        tau = d["tau"].values
        lab = case_label(case, var)
        _band(
            ax[0, 0],
            tau,
            d["weight_mean"].values,
            d["weight_mean_sem"].values,
            col,
            rf"$M_w$, {lab}",
            floor=1e-3,
        )
        g = number.get(tuple(case.items()))
        if g is not None:
            _band(
                ax[0, 0],
                tau,
                g["mean_size"].values,
                g["mean_size_sem"].values,
                col,
                r"$\langle M\rangle$",
                "--",
                1e-3,
            )
    ax[0, 0].set(
        xscale="log",
        yscale="log",
        xlabel=r"$\tau$",
        ylabel="cluster size",
        title=r"weight average $M_w$ (solid), number average $\langle M\rangle$ (dashed)",
    )
    ax[0, 0].title.set_fontsize("small")
    ax[0, 0].legend(fontsize="x-small")
    ax[0, 0].grid(True, which="major", alpha=0.3)
    for i, (case, d) in enumerate(items):
        a = ax[0, i + 1]
        M = d["cluster_size"].values
        taus = d["size_tau"].values
        for j, col in enumerate(colours(taus.size)):
            y = d["distribution"].values[j]
            ok = np.isfinite(y) & (y > 0)
            a.plot(M[ok], y[ok], "o-", ms=2.5, lw=0.8, color=col, label=rf"$\tau$ = {taus[j]:.3g}")
        a.set(
            xscale="log",
            yscale="log",
            xlabel="cluster size M",
            ylabel="n(M) (clusters per size, log bins)",
            title=case_label(case, var),
        )
        a.grid(True, which="major", alpha=0.3)
        a.legend(fontsize="x-small")
    return fig


def plot_order(order) -> Figure:  # noqa: F821
    """Mean local order (left: psi6_mean of disks, q6_mean of spheres) and crystalline fraction
    (right) against tau, bands: standard error over seeds."""
    fig, ax = figure(2)
    var = varying(order.cases)
    q6 = getattr(order, "order_parameter", "psi6") == "q6"
    loc = "q6_mean" if q6 else "psi6_mean"
    for (case, d), col in zip(order.per_case, colours(len(order.cases))):
        tau = d["tau"].values
        lab = case_label(case, var)
        _band(ax[0, 0], tau, d[loc].values, d[loc + "_sem"].values, col, lab)
        _band(ax[0, 1], tau, d["crystalline"].values, d["crystalline_sem"].values, col, lab, floor=0.0)
    o = order.options
    ylabel = r"$\langle q_6 \rangle$" if q6 else r"$\langle|\psi_6|\rangle$"
    ax[0, 0].set(xscale="log", xlabel=r"$\tau$", ylabel=ylabel, title="mean local order")
    if q6:
        crit = rf"$\geq {o.get('min_neighbours', '?')}$ bonds $q_6 \cdot q_6 > {o.get('threshold', '?')}$"
    else:
        crit = rf"$|\psi_6| > {o.get('threshold', '?')}$, $\geq {o.get('min_neighbours', '?')}$ neighbours"
    ax[0, 1].set(xscale="log", xlabel=r"$\tau$", ylabel="crystalline fraction", title=crit)
    for a in ax[0]:
        a.legend(fontsize="small")
        a.grid(True, which="major", alpha=0.3)
    return fig


def _panels(n: int, width: float = 3.8):
    ncols = n if n <= 4 else int(math.ceil(n / 2))
    nrows = int(math.ceil(n / ncols))
    fig, ax = figure(ncols, nrows, width=width, height=3.6)
    for j in range(n, nrows * ncols):
        ax[j // ncols, j % ncols].set_visible(False)
    return fig, [ax[i // ncols, i % ncols] for i in range(n)]


def plot_psi6_snapshots(
    taus, xs, ys, psi6, box_length: float, diameter: float, title: str = "", label: str | None = None
) -> Figure:  # noqa: F821
    """Disks at their true size coloured by |psi6| (0 to 1; light grey: NaN, e.g. too few neighbours),
    one panel per tau. ``label``: the colour bar's label (default |psi6|; the 3D report draws a slab of
    spheres coloured by q6 with it)."""
    from matplotlib import colormaps
    from matplotlib.collections import EllipseCollection
    from matplotlib.colors import Normalize

    fig, axes = _panels(len(taus))
    cmap = colormaps["viridis"].with_extremes(bad="0.82")
    coll = None
    for a, t, x, y, p in zip(axes, taus, xs, ys, psi6):
        x, y, p = (np.asarray(v, dtype=float) for v in (x, y, p))
        ok = np.isfinite(x) & np.isfinite(y)
        dd = np.full(ok.sum(), diameter)
        coll = EllipseCollection(
            dd,
            dd,
            np.zeros(ok.sum()),
            units="xy",
            offsets=np.column_stack([np.mod(x[ok], box_length), np.mod(y[ok], box_length)]),
            offset_transform=a.transData,
            cmap=cmap,
            norm=Normalize(0.0, 1.0),
            linewidths=0,
        )
        coll.set_array(np.ma.masked_invalid(p[ok]))
        a.add_collection(coll)
        a.set(
            xlim=(0, box_length),
            ylim=(0, box_length),
            aspect="equal",
            xticks=[],
            yticks=[],
            title=rf"$\tau$ = {t:.3g}",
        )
    if coll is not None:
        label = r"$|\psi_6|$ (bond-orientational order)" if label is None else label
        fig.colorbar(coll, ax=axes, shrink=0.8, label=label)
    if title:
        fig.suptitle(title)
    return fig


def vorticity(ux: np.ndarray, uy: np.ndarray, box_side: float) -> np.ndarray:
    """Vorticity ``w = d uy/dx - d ux/dy`` of a periodic field on boxes ``[box_y, box_x]`` of side
    ``box_side`` (central differences; empty boxes (NaN) count as 0 velocity)."""
    ux = np.nan_to_num(np.asarray(ux, dtype=float))
    uy = np.nan_to_num(np.asarray(uy, dtype=float))
    dvy_dx = (np.roll(uy, -1, axis=1) - np.roll(uy, 1, axis=1)) / (2.0 * box_side)
    dux_dy = (np.roll(ux, -1, axis=0) - np.roll(ux, 1, axis=0)) / (2.0 * box_side)
    return dvy_dx - dux_dy


def _blocks(z: np.ndarray, f: int) -> np.ndarray:
    """Mean of ``z`` over blocks of f x f boxes (empty boxes count as 0; the remainder is left out)."""
    m = (z.shape[0] // f) * f
    return np.nan_to_num(z[:m, :m]).reshape(m // f, f, m // f, f).mean(axis=(1, 3))


def plot_flow_field(taus, ux, uy, box_length: float, title: str = "", arrows: int = 16) -> Figure:  # noqa: F821
    """Coarse-grained velocity field per tau: vorticity (colour, in units of its rms) with arrows of
    the velocity averaged over blocks of boxes (about ``arrows`` per side, scaled per panel)."""
    from matplotlib import colormaps

    fig, axes = _panels(len(taus))
    im = None
    for a, t, u, v in zip(axes, taus, ux, uy):
        u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
        nb = u.shape[0]
        b = box_length / nb
        w = vorticity(u, v, b)
        rms = float(np.sqrt(np.mean(w * w))) or 1.0
        im = a.imshow(
            w / rms,
            origin="lower",
            extent=(0, box_length, 0, box_length),
            cmap=colormaps["RdBu_r"],
            vmin=-3,
            vmax=3,
            interpolation="nearest",
        )
        f = max(1, nb // arrows)
        c = (np.arange(nb // f) + 0.5) * f * b
        X, Y = np.meshgrid(c, c)
        a.quiver(X, Y, _blocks(u, f), _blocks(v, f), color="k", width=0.004, pivot="middle")
        a.set(
            xlim=(0, box_length),
            ylim=(0, box_length),
            aspect="equal",
            xticks=[],
            yticks=[],
            title=rf"$\tau$ = {t:.3g}",
        )
    if im is not None:
        fig.colorbar(im, ax=axes, shrink=0.8, label="vorticity / rms (arrows: velocity)")
    if title:
        fig.suptitle(title)
    return fig

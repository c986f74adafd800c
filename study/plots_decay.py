"""Figures of the energy-decay exponent: local slope alpha(tau) and the fit-window map.

Same conventions as :mod:`study.plots`: every function returns a :class:`matplotlib.figure.Figure`
built without pyplot (Agg canvas, no display needed); write it with :func:`study.plots.save`.
Inputs are the results of :mod:`study.slopes`, one per case, as ``(case, result)`` pairs where
*case* is a ``{case_key: value}`` dict (labelled like :func:`study.plots.case_label`) or a string.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from study.plots import case_label, colours, figure
from study.slopes import LocalSlopes, Plateau, WindowMap

#: The 2D prediction alpha = d/2 = 1 (Brito & Ernst, Europhys. Lett. 43 (1998) 497); 1.5 in 3D
#: (Nie, Ben-Naim & Chen, Phys. Rev. Lett. 89 (2002) 204301), passed as ``theory`` / ``centre``.
THEORY_ALPHA = 1.0


def _labels(items) -> list[str]:
    cases = [c for c, _ in items]
    dicts = [c for c in cases if isinstance(c, dict)]
    varying = {k for k in (dicts[0] if dicts else {}) if len({d.get(k) for d in dicts}) > 1}
    return [case_label(c, varying) if isinstance(c, dict) else str(c) for c in cases]


def _check_items(items, cls, what: str) -> list:
    items = list(items)
    if not items:
        raise ValueError(f"{what}: no cases to plot")
    for c, r in items:
        if not isinstance(r, cls):
            raise TypeError(
                f"{what}: expected (case, {cls.__name__}) pairs, got a {type(r).__name__} for {c!r}"
            )
    return items


def plot_local_slopes(
    items: Sequence[tuple[dict | str, LocalSlopes]],
    plateaus: Sequence[Plateau | None] | None = None,
    paper: Sequence[float | None] | None = None,
    theory: float = THEORY_ALPHA,
):
    """alpha(tau) = -d ln E / d ln tau per case.

    Left: mean over seeds with a band of +-1 standard error; a plateau (if given and found) as a
    horizontal bar over its tau range with its error; *paper* values (positive alpha, e.g. 0.920)
    as dashed lines; the prediction alpha = d/2 (*theory*: 1 in 2D, 1.5 in 3D)
    dotted. Right: every seed's alpha (thin lines)
    and alpha of the ensemble-mean E (thick). The legend names the cases by colour and, in grey,
    the kinds of mark (plateau, paper value) that are drawn, so that it stays short for many cases.
    """
    from matplotlib.lines import Line2D

    items = _check_items(items, LocalSlopes, "plot_local_slopes")
    n = len(items)
    plateaus = [None] * n if plateaus is None else list(plateaus)
    paper = [None] * n if paper is None else list(paper)
    if len(plateaus) != n or len(paper) != n:
        raise ValueError(
            f"plot_local_slopes: {n} cases but {len(plateaus)} plateaus and {len(paper)} paper values"
        )
    fig, ax = figure(2)
    left, right = ax[0, 0], ax[0, 1]
    for (_case, ls), lab, col, pl, pv in zip(items, _labels(items), colours(n), plateaus, paper):
        tau = ls.tau
        ok = (tau > 0) & np.isfinite(ls.mean)
        left.plot(tau[ok], ls.mean[ok], "-", color=col, label=lab)
        band = ok & np.isfinite(ls.err)
        left.fill_between(
            tau[band], (ls.mean - ls.err)[band], (ls.mean + ls.err)[band], color=col, alpha=0.25, lw=0
        )
        if pl is not None and pl.found:
            left.hlines(pl.alpha, pl.tau_min, pl.tau_max, color=col, lw=3.0, alpha=0.8)
            if math.isfinite(pl.err):
                left.fill_between(
                    [pl.tau_min, pl.tau_max],
                    pl.alpha - pl.err,
                    pl.alpha + pl.err,
                    color=col,
                    alpha=0.35,
                    lw=0,
                )
        if pv is not None and math.isfinite(pv):
            left.axhline(pv, color=col, ls="--", lw=0.8)
        for a in ls.alpha:
            m = (tau > 0) & np.isfinite(a)
            right.plot(tau[m], a[m], "-", color=col, lw=0.5, alpha=0.6)
        m = (tau > 0) & np.isfinite(ls.alpha_ens)
        right.plot(tau[m], ls.alpha_ens[m], "-", color=col, lw=1.8, label=lab)
    if not any(np.isfinite(ls.mean).any() or np.isfinite(ls.alpha_ens).any() for _, ls in items):
        # no window anywhere holds enough samples (a short or sparse tau grid): say so, on a valid axis
        pos = np.concatenate([ls.tau[ls.tau > 0] for _, ls in items])
        for a in (left, right):
            if pos.size:
                a.set_xlim(pos.min() / 1.5, pos.max() * 1.5)
            a.text(
                0.5,
                0.5,
                "no local slope: every smoothing window\nholds too few samples",
                transform=a.transAxes,
                ha="center",
                va="center",
            )
    for a in (left, right):
        a.axhline(theory, color="k", ls=":", lw=1.0, label=rf"$d/2 = {theory:g}$")
        a.set(xscale="log", xlabel=r"$\tau$", ylabel=r"$\alpha = -\mathrm{d}\ln E / \mathrm{d}\ln\tau$")
        a.grid(True, which="major", alpha=0.3)
    marks = []
    if any(pl is not None and pl.found for pl in plateaus):
        marks.append(Line2D([], [], color="0.45", lw=3.0, label="plateau (value, range)"))
    if any(pv is not None and math.isfinite(pv) for pv in paper):
        marks.append(Line2D([], [], color="0.45", ls="--", lw=0.8, label="Luding 2002, same r"))
    handles, _ = left.get_legend_handles_labels()
    left.legend(handles=handles + marks, fontsize="small")
    right.legend(fontsize="small")
    w = items[0][1].width
    left.set_title(f"mean over seeds $\\pm$ s.e. (window {w / math.log(10.0):.2g} decade; bars: plateau)")
    right.set_title(r"single seeds (thin) and $\alpha$ of $\langle E\rangle$ (thick)")
    return fig


def _text_colour(rgba) -> str:
    """Black on light cells, white on dark ones (relative luminance, ITU-R BT.709 weights)."""
    r, g, b = rgba[:3]
    return "k" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.45 else "w"


def plot_window_maps(items: Sequence[tuple[dict | str, WindowMap]], centre: float = -THEORY_ALPHA):
    """Heat maps of the fitted exponent (left; diverging colours centred on *centre*, the prediction
    -d/2: -1 in 2D, -1.5 in 3D, cells annotated) and its jackknife seed error (right) for every window
    [start, end], one row per case; blank cells: end <= start or too few samples."""
    from matplotlib import colormaps
    from matplotlib.colors import TwoSlopeNorm

    items = _check_items(items, WindowMap, "plot_window_maps")
    fig, ax = figure(2, len(items), width=5.2, height=4.4)
    finite = np.concatenate([wm.exponent[np.isfinite(wm.exponent)] for _, wm in items])
    span = float(np.max(np.abs(finite - centre))) if finite.size else 0.5
    span = max(span, 1e-3)
    norm = TwoSlopeNorm(vcenter=centre, vmin=centre - span, vmax=centre + span)
    for row, ((_case, wm), lab) in enumerate(zip(items, _labels(items))):
        m = wm.edges.size
        labels = [f"{v:g}" for v in wm.edges]
        for col, (data, cmap, title) in enumerate(
            [
                (wm.exponent, colormaps["coolwarm"], f"fitted exponent ({lab})"),
                (wm.err, colormaps["magma_r"], f"seed error (jackknife) ({lab})"),
            ]
        ):
            a = ax[row, col]
            z = np.ma.masked_invalid(data[:-1, 1:].T)  # x: start edges[:-1], y: end edges[1:]
            mesh = a.pcolormesh(
                np.arange(m), np.arange(m), z, cmap=cmap, norm=norm if col == 0 else None, shading="flat"
            )
            bar = fig.colorbar(mesh, ax=a, shrink=0.9)
            bar.set_label("exponent of E" if col == 0 else "jackknife error of the exponent")
            if m <= 13:
                for i in range(m - 1):
                    for j in range(i + 1, m):
                        v = data[i, j]
                        if math.isfinite(v):
                            txt = f"{v:.2f}" if col == 0 else f"{v:.3f}"
                            a.text(
                                i + 0.5,
                                j - 0.5,
                                txt,
                                ha="center",
                                va="center",
                                fontsize=6,
                                color=_text_colour(mesh.cmap(mesh.norm(v))),
                            )
            if not np.isfinite(data).any():
                a.text(0.5, 0.5, "no window holds enough samples", transform=a.transAxes, ha="center")
            a.set_xticks(np.arange(m - 1) + 0.5, labels[:-1], rotation=90, fontsize="small")
            a.set_yticks(np.arange(m - 1) + 0.5, labels[1:], fontsize="small")
            a.set(xlabel=r"window start $\tau$", ylabel=r"window end $\tau$", title=title, aspect="equal")
            a.title.set_fontsize("small")
    return fig

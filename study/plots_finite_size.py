"""Figure of the finite-size analysis (:class:`study.analysis.FiniteSize`): the local exponent for
every N, the window exponents against the box size, and the steepening onset against the box.

Same conventions as :mod:`study.plots`: a :class:`matplotlib.figure.Figure` built without pyplot;
write it with :func:`study.plots.save`.
"""

from __future__ import annotations

import math

import numpy as np

from study.plots import colours, figure

#: The 2D prediction alpha = d/2 = 1 (Brito & Ernst, Europhys. Lett. 43 (1998) 497).
THEORY_ALPHA = 1.0
_STYLES = ("-", "--", ":", "-.")


def plot_finite_size(fs, paper: dict | None = None):
    """Three panels from a computed :class:`~study.analysis.FiniteSize`.

    (a) alpha(tau) of <E> per case, colour by N, line style by r, the 2D prediction dotted, the onset
    tau_steep marked; (b) the exponent of every fit window against L / lambda_c with jackknife error
    bars, the paper's exponent (``paper``: {r: exponent}) as short dashes on the left and -d/2 dotted;
    (c) tau_steep against L / d (log-log) with the fitted power law tau_steep ~ L^z per r.
    """
    per_case = fs.by_size  # r falling, then N rising
    if not per_case:
        raise ValueError("plot_finite_size: the analysis has no cases")
    sizes = sorted({int(c["n_particles"]) for c, _ in per_case})
    rs = sorted({float(c["restitution"]) for c, _ in per_case}, reverse=True)
    col = dict(zip(sizes, colours(len(sizes))))
    sty = {r: _STYLES[i % len(_STYLES)] for i, r in enumerate(rs)}
    fig, axes = figure(3, 1, width=5.0, height=4.2)
    ax1, ax2, ax3 = axes[0]

    for case, d in per_case:
        n, r = int(case["n_particles"]), float(case["restitution"])
        tau = np.asarray(d["tau"].values, dtype=float)
        a = np.asarray(d["alpha_ens"].values, dtype=float)
        ok = (tau > 0) & np.isfinite(a)
        ax1.plot(tau[ok], a[ok], sty[r], color=col[n], lw=1.4, label=f"N = {n}, r = {r:g}")
        ts = float(d["tau_steep"])
        if math.isfinite(ts):
            ax1.plot([ts], [np.interp(math.log(ts), np.log(tau[ok]), a[ok])], "o", color=col[n], ms=5)
    ax1.axhline(THEORY_ALPHA, color="0.4", ls=":", lw=1.0)
    ax1.set_xscale("log")
    ax1.set_xlabel("tau")
    ax1.set_ylabel("alpha = -d ln <E> / d ln tau")
    ax1.set_title("(a) local exponent; circles: onset tau_steep")
    ax1.legend(fontsize=7, ncol=2)

    markers = ("o", "s", "^", "D")
    windows = fs.windows
    for k, (lo, hi) in enumerate(windows):
        for r in rs:
            items = [(c, d) for c, d in per_case if float(c["restitution"]) == r]
            x = np.array([float(d["box_over_lambda_c"]) for _, d in items])
            y = np.array([float(d["window_exponent"][k]) for _, d in items])
            e = np.array([float(d["window_exponent_err"][k]) for _, d in items])
            ax2.errorbar(
                x * (1.0 + 0.03 * k),
                y,
                yerr=np.where(np.isfinite(e), e, 0.0),
                fmt=markers[k % 4] + sty[r],
                color=colours(len(windows))[k],
                ms=5,
                capsize=2,
                lw=1.0,
                label=f"tau {lo:g}-{hi:g}, r = {r:g}",
            )
    for r, p in (paper or {}).items():
        if r in rs:
            ax2.axhline(p, color="0.6", ls=(0, (2, 4)), lw=0.8)
    ax2.axhline(-THEORY_ALPHA, color="0.4", ls=":", lw=1.0)
    ax2.set_xscale("log")
    ax2.set_xlabel("L / lambda_c")
    ax2.set_ylabel("fitted exponent of <E>")
    ax2.set_title("(b) window exponents; dotted: -d/2, grey: paper")
    ax2.legend(fontsize=7)

    trends = fs.trends
    for r in rs:
        items = [(c, d) for c, d in per_case if float(c["restitution"]) == r]
        L = np.array([float(d["box_length"]) for _, d in items])
        ts = np.array([float(d["tau_steep"]) for _, d in items])
        er = np.array([float(d["tau_steep_err"]) for _, d in items]) * ts
        ok = np.isfinite(ts)
        if not ok.any():
            continue
        ax3.errorbar(
            L[ok],
            ts[ok],
            yerr=np.where(np.isfinite(er[ok]), er[ok], 0.0),
            fmt="o" + sty[r],
            color="k",
            ms=5,
            capsize=2,
            lw=0.8,
            label=f"r = {r:g}",
        )
        tr = next((v for (rr, _), v in trends.items() if rr == r), None)
        if tr is not None and math.isfinite(tr["z"]) and ok.sum() >= 2:
            xs = np.geomspace(L[ok].min(), L[ok].max(), 20)
            c0 = np.mean(np.log(ts[ok]) - tr["z"] * np.log(L[ok]))
            ax3.plot(
                xs,
                np.exp(c0) * xs ** tr["z"],
                sty[r],
                color="tab:red",
                lw=1.0,
                label=f"L^{tr['z']:.2f}" + (f" +- {tr['z_err']:.2f}" if math.isfinite(tr["z_err"]) else ""),
            )
    ax3.set_xscale("log")
    ax3.set_yscale("log")
    ax3.set_xlabel("L / d")
    ax3.set_ylabel("tau_steep")
    ax3.set_title("(c) steepening onset against the box")
    ax3.legend(fontsize=7)
    return fig

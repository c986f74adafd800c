"""Figures beyond the paper (S. Luding, C. R. Physique 3 (2002) 153-161): the TC-elastic fraction and
the velocity statistics (Sonine coefficients and the reduced-speed distribution against the
homogeneous cooling state, van Noije & Ernst, Granular Matter 1 (1998) 57).

As :mod:`study.plots`: every function returns a :class:`matplotlib.figure.Figure` built without pyplot;
inputs are computed analysis objects of :mod:`study.analysis`; ``study.plots.save`` writes a PNG.
"""

from __future__ import annotations

import math

import numpy as np

from study.plots import case_label, colours, figure, positive, varying


def plot_tc_fraction(tcf) -> Figure:  # noqa: F821
    """The fraction of each sample interval's collisions made elastic by the TC model against tau
    (seed mean, band: standard error), log-log; dotted: the fraction of all collisions."""
    fig, ax = figure(1, width=5.6, height=4.0)
    a = ax[0, 0]
    var = varying(tcf.cases)
    for (case, d), col in zip(tcf.per_case, colours(len(tcf.cases))):
        tau, m, s = d["tau"].values, d["mean"].values, d["sem"].values
        ok = positive(tau, m) & (m > 0)
        a.plot(tau[ok], m[ok], "-", color=col, label=case_label(case, var))
        lo = np.where(np.isfinite(s), np.maximum(m - s, 0.5 * m), m)
        a.fill_between(tau[ok], lo[ok], (m + np.nan_to_num(s))[ok], color=col, alpha=0.25, lw=0)
        overall = float(d["overall"].values)
        if math.isfinite(overall) and overall > 0:
            a.axhline(overall, color=col, ls=":", lw=1.0)
    a.set(
        xscale="log",
        yscale="log",
        xlabel=r"$\tau$",
        ylabel="TC-elastic fraction of the collisions",
        title="collisions made elastic by the TC model (dotted: all collisions)",
    )
    a.title.set_fontsize("small")
    a.legend(fontsize="small")
    a.grid(True, which="major", alpha=0.3)
    return fig


def plot_sonine(vel) -> Figure:  # noqa: F821
    """a2(tau) (left) and a3(tau) (right), seed mean with standard-error bands; dashed: a2 of van
    Noije & Ernst (1998) per case; grey band: the tau window of the homogeneous-regime average."""
    fig, ax = figure(2, width=5.0, height=3.8)
    var = varying(vel.cases)
    lo, hi = vel.tau_window
    for (case, d), col in zip(vel.per_case, colours(len(vel.cases))):
        tau = d["tau"].values
        for a, name in zip(ax[0], ("a2", "a3")):
            m, s = d[f"{name}_mean"].values, d[f"{name}_sem"].values
            ok = positive(tau, m)
            a.plot(tau[ok], m[ok], "-", color=col, lw=1.0, label=case_label(case, var))
            sb = np.nan_to_num(s)
            a.fill_between(tau[ok], (m - sb)[ok], (m + sb)[ok], color=col, alpha=0.25, lw=0)
        th = float(d["a2_theory"].values)
        if math.isfinite(th):
            ax[0, 0].axhline(th, color=col, ls="--", lw=1.2)
    ax[0, 1].axhline(0.0, color="k", ls="--", lw=0.8)
    for a, name in zip(ax[0], ("a_2", "a_3")):
        a.axvspan(lo, hi, color="0.85", zorder=0)
        a.axhline(0.0, color="0.5", lw=0.5)
        a.set(xscale="log", xlabel=r"$\tau$", ylabel=rf"${name}$")
        a.grid(True, which="major", alpha=0.3)
        a.legend(fontsize="small")
    ax[0, 0].set_title("dashed: van Noije & Ernst (1998)", fontsize="small")
    ax[0, 1].set_title("first Sonine approximation: a3 = 0", fontsize="small")
    return fig


def plot_speed_distribution(vel) -> Figure:  # noqa: F821
    """P(c) of the reduced speed at chosen tau, log-linear (the high-energy tail), one panel per case,
    with the Maxwellian (black; 2 c exp(-c^2) in 2D, 4 c^2 exp(-c^2)/sqrt(pi) in 3D, the dimension of
    ``vel``) and its first Sonine correction with the theoretical a2 (dashed); below each, the ratio to
    the Maxwellian."""
    from study.analysis.velocity import maxwell_speed_pdf, sonine_s2, sonine_speed_pdf

    items = vel.per_case
    n = len(items)
    fig, ax = figure(n, 2, width=4.6, height=3.2)
    var = varying(vel.cases)
    dim = int(getattr(vel, "dimension", 2))
    mlabel = r"$2c\,e^{-c^2}$" if dim == 2 else r"$4c^2 e^{-c^2}/\sqrt{\pi}$"
    for i, (case, d) in enumerate(items):
        top, bot = ax[0, i], ax[1, i]
        c = d["reduced_speed"].values
        cf = np.linspace(0.0, float(c[-1]) + 0.5 * float(c[1] - c[0]), 400)
        th = float(d["a2_theory"].values)
        taus = d["velocity_tau"].values
        P = d["distribution"].values
        for k, col in enumerate(colours(taus.size)):
            ok = P[k] > 0
            top.plot(c[ok], P[k][ok], "o", ms=2.0, color=col, label=rf"$\tau$ = {taus[k]:.3g}")
            bot.plot(c[ok], P[k][ok] / maxwell_speed_pdf(c[ok], dim), "-", lw=0.9, color=col)
        top.plot(cf, maxwell_speed_pdf(cf, dim), "-", color="k", lw=1.0, label="Maxwell " + mlabel)
        bot.axhline(1.0, color="k", lw=1.0)
        if math.isfinite(th):
            sl = rf"$[1 + a_2 S_2(c^2)]$, $a_2$ = {th:.4f}"
            top.plot(
                cf,
                np.where(sonine_speed_pdf(cf, th, d=dim) > 0, sonine_speed_pdf(cf, th, d=dim), np.nan),
                "--",
                color="k",
                lw=1.0,
                label=sl,
            )
            bot.plot(
                cf,
                1.0 + th * sonine_s2(cf * cf, dim),  # the ratio of the Sonine form to the Maxwellian
                "--",
                color="k",
                lw=1.0,
            )
        occupied = np.flatnonzero((np.nan_to_num(P) > 0).any(axis=0))
        c_top = float(c[occupied[-1]]) + 0.4 if occupied.size else float(c[-1])
        for a in (top, bot):
            a.set_xlim(0.0, c_top)
        pos = P[np.isfinite(P) & (P > 0)]
        floor = 0.3 * float(pos.min()) if pos.size else 1e-6  # a third of one particle's density
        top.set(yscale="log", ylim=(floor, 2.0), xlabel=r"$c = |v - u|/v_T$", ylabel=r"$P(c)$")
        top.set_title(case_label(case, var), fontsize="small")
        ratio = r"$P(c) / (2c\,e^{-c^2})$" if dim == 2 else r"$P(c) / (4c^2 e^{-c^2}/\sqrt{\pi})$"
        bot.set(yscale="log", ylim=(0.1, 30.0), xlabel=r"$c$", ylabel=ratio)
        top.legend(fontsize="x-small")
        for a in (top, bot):
            a.grid(True, which="major", alpha=0.3)
    return fig

"""Campaign report: the paper's figures (PNG) and the comparison table in ``DIR/report/report.md``.

``report_campaign(dir)`` opens the ensemble, runs :func:`study.analysis.run_analyses`, writes
``DIR/analysis.nc`` (as ``study analyze`` does) and draws, as far as the campaign's probes allow:

* ``fig1_snapshots_r<r>.png`` — Fig. 1, disks coloured by collision rate (probe ``snapshot``; read
  from one run file per restitution: largest N, lowest seed);
* ``fig2_energy.png`` — Fig. 2, E and t_E/t_n against tau with Haff's law (probe ``energy``);
* ``fig4_pair_correlation.png`` — Fig. 4, g(r/d) (probe ``rdf``);
* ``fig5_clusters.png`` — Fig. 5, <M> and M_max (probe ``clusters``);
* ``fig6_collision_counts_<case>.png`` — Fig. 6, P(C) with Poisson and Eq. (5) (probe
  ``collision_counts``);
* ``decay_local_slopes.png`` and ``decay_window_maps.png`` — the local exponent alpha(tau) with its
  plateau and the exponent of every fit window (probe ``energy``; :func:`decay_exponent_section`,
  which also writes the section with their method and the window-map tables).
* beyond the paper (issue 11): ``flow_energy.png`` and ``flow_spectra.png`` (probes ``energy`` and
  ``flow``, with the critical wavenumber of the shear instability), ``cluster_sizes.png`` (weight and
  number average, n(M)) and the cutoff-sensitivity table (probe ``clusters``), ``order_psi6.png``
  (probe ``order``), ``snapshots_psi6_r<r>.png`` and ``flow_field_r<r>.png`` (per-particle |psi6| and
  the coarse-grained velocity field, read from the run files when they have them).

Reference: S. Luding, C. R. Physique 3 (2002) 153-161.

Spheres (a campaign of 3D runs, :func:`study.analysis.dimension.campaign_dimension`): the same figures
and sections in their 3D form (Fig. 1 as a slab and a projection, g(r) with the fcc and hcp peaks,
Steinhardt q6 in place of psi6, the 3D Enskog, Haff and Sonine formulas, the prediction E ~ t^(-3/2));
the text names spheres, not disks.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np

from solver.atomic import atomic_write_text
from study import io as study_io
from study import layout, plots, plots_structure
from study.analysis import (
    ANALYSIS_FILE,
    PAPER,
    case_label,
    format_table,
    format_value,
    realization_counts,
    run_campaign_analyses,
    summary_rows,
    write_analysis,
)
from study.analysis.dimension import FCC_PEAKS, HCP_PEAKS, campaign_dimension, decay_prediction, particles
from study.analysis.finite_size import format_onset

REPORT_DIR = layout.REPORT_DIR


def _slug(case: dict) -> str:
    sym = {"restitution": "r", "n_particles": "N", "packing_fraction": "nu"}
    return "_".join(f"{sym.get(k, k)}{v:g}" for k, v in case.items())


def _snapshot_runs(directory: Path, ds) -> list[tuple[float, Path]]:
    """Per restitution (descending, the paper's r = 0.9 first): the run file to draw Fig. 1 from."""
    if "run_id" not in ds.coords:
        return []
    out = []
    r = np.asarray(ds["restitution"].values)
    n = np.asarray(ds["n_particles"].values)
    seed = np.asarray(ds["seed"].values)
    ids = np.asarray(ds["run_id"].values)
    for rv in sorted(set(r.tolist()), reverse=True):
        sel = np.flatnonzero(r == rv)
        best = sel[np.lexsort((seed[sel], -n[sel]))[0]]
        out.append((float(rv), layout.run_file(directory, str(ids[best]))))
    return out


def _box_geometry(run) -> tuple[float, float]:
    """(box side L, mean diameter d) in m from a run file's attributes."""
    if int(run.attrs.get("dimension", 2)) == 3:  # spheres: the box side the run file records
        d = float(run.attrs["diameter"])
        if "diameters" in run.attrs:
            d = float(np.asarray(run.attrs["diameters"], dtype=float).mean())
        return float(run.attrs["box_length"]), d
    L = float(
        np.sqrt(
            float(run.attrs["n_particles"])
            * np.pi
            * float(run.attrs["diameter"]) ** 2
            / (4.0 * float(run.attrs["packing_fraction"]))
        )
    )
    d = float(run.attrs["diameter"])
    dd = study_io.particle_array(run, "diameters")
    if dd is not None:  # polydisperse: true box side from the per-particle diameters
        L = float(np.sqrt(np.sum(np.pi * dd**2 / 4.0) / float(run.attrs["packing_fraction"])))
        d = float(dd.mean())
    return L, d


def _snapshot_figure(path: Path, title: str):
    import xarray as xr

    if not path.exists():
        return None
    with xr.open_dataset(path, engine="netcdf4") as run:
        if "snapshot_x" not in run:
            return None
        taus = np.asarray(run["snapshot_tau"].values, dtype=float)
        keep = np.flatnonzero(np.isfinite(taus))
        if keep.size == 0:
            return None
        xs = run["snapshot_x"].values[keep]
        ys = run["snapshot_y"].values[keep]
        rates = run["snapshot_rate"].values[keep]
        L, d = _box_geometry(run)
        if "snapshot_z" in run:  # spheres: a slab and the projection, rates relative to t_E(0)^-1
            zs = run["snapshot_z"].values[keep]
            rate0 = 1.0 / float(run.attrs["t_E0"])
            lo, hi = (x / PAPER["t_E_inv0"] * rate0 for x in plots.RATE_RANGE)
            return plots.plot_snapshots3d(
                taus[keep], xs, ys, zs, rates, L, d, title=title, rate_range=(lo, hi)
            )
    return plots.plot_snapshots(taus[keep], xs, ys, rates, L, d, title=title)


# ---- the energy-decay exponent: local slopes, plateau and fit windows ('slopes', 'windows') --------
LOCAL_SLOPES_FIGURE = "decay_local_slopes.png"
WINDOW_MAPS_FIGURE = "decay_window_maps.png"


def _paper_order(item) -> float:
    """Sort key of ``(case, ...)`` items: the paper's order, r = 0.9 first (as the table)."""
    return -float(item[0].get("restitution", 0.0))


def decay_exponent_section(results: dict, out: Path, counts: dict | None = None, dimension: int = 2):
    """Figures and Markdown of the analyses 'slopes' (:class:`study.analysis.LocalExponent`) and
    'windows' (:class:`study.analysis.FitWindowMap`): returns ``([(file name, caption)], lines)``;
    nothing when neither ran (no energy probe). The methods are described with the options the
    analyses actually used (smoothing width, plateau k and span, window edges)."""
    from study import plots_decay
    from study.slopes import window_map_table

    alpha = decay_prediction(dimension)
    figures: list[tuple[str, str]] = []
    lines: list[str] = []
    if "slopes" not in results and "windows" not in results:
        return figures, lines
    lines += ["## Local slopes, plateau and fit windows", ""]
    if "slopes" in results:
        sl = results["slopes"]
        objs = sorted(sl.objects, key=_paper_order)
        paper = []
        for case, _, _ in objs:
            r = case.get("restitution")
            p = PAPER["decay_exponent"].get(round(float(r), 6)) if r is not None else None
            paper.append(None if p is None or dimension != 2 else -p)  # the paper's exponents are 2D
        extra = {} if dimension == 2 else {"theory": alpha}  # 2D: the call as before
        fig = plots_decay.plot_local_slopes(
            [(c, ls) for c, ls, _ in objs], plateaus=[p for _, _, p in objs], paper=paper, **extra
        )
        plots.save(fig, out / LOCAL_SLOPES_FIGURE)
        figures.append(
            (
                LOCAL_SLOPES_FIGURE,
                "Local exponent alpha(tau) = -d ln E / d ln tau: left, mean over seeds with a band of "
                "+-1 standard error, the plateau (thick bar: its tau range and value, shaded: its "
                "jackknife error), "
                + (
                    "the paper's exponent for the same r dashed (Sec. 3.1: 0.920, 0.927, "
                    "0.941 for r = 0.9, 0.8, 0.6) and the 2D prediction d/2 = 1 dotted; "
                    if dimension == 2
                    else "the 3D prediction of the clustering regime, alpha = d/2 = 1.5 (E ~ t^(-3/2); "
                    "Brito & Ernst, EPL 43 (1998) 497; Nie, Ben-Naim & Chen, PRL 89 (2002) 204301) "
                    "dotted; "
                )
                + f"right, every seed's alpha (thin) and alpha of the ensemble-mean E (thick). "
                f"Smoothing: {sl.method()}.",
            )
        )
        lines += [
            f"- Local exponent alpha(tau) = -d ln E / d ln tau, per seed: {sl.method()}. The smoothing "
            "trades bias for noise: the bias is ~ alpha'' w^2 / 40 (w the full width in ln tau, alpha'' "
            "the curvature of alpha in ln tau), the noise ~ w^(-3/2); alpha is not computed within w/2 "
            "of the ends of a seed's data. The band is the standard error of the mean over seeds.",
            "- Plateau: the criterion applies to every point of the range, with the seed error pooled "
            "over the smoothing window; its value carries, besides the jackknife error, a systematic "
            "error up to its flatness (the largest |alpha - A| in the range). More seeds can split or "
            "remove a plateau; none found is reported as such, not guessed.",
        ]
    if "windows" in results:
        wn = results["windows"]
        maps = sorted(wn.maps, key=_paper_order)
        extra = {} if dimension == 2 else {"centre": -alpha}
        plots.save(plots_decay.plot_window_maps(maps, **extra), out / WINDOW_MAPS_FIGURE)
        figures.append(
            (
                WINDOW_MAPS_FIGURE,
                "Fit-window map: the exponent of E fitted in every window [start, end] (left; colours "
                f"centred on the {dimension}D prediction {-alpha:g}, cells annotated) and its "
                "delete-one-seed jackknife error (right), one row per case; blank: end <= start or too "
                "few samples. "
                f"Method: {wn.method()}.",
            )
        )
        lines += [
            f"- Window map: {wn.method()}. The tables give exponent ± error, rows: start, columns: end.",
            "",
        ]
        for case, wm in maps:
            n = None if counts is None else counts.get(tuple(case.values()))
            lines += [f"**{case_label(case, n)}**", "", window_map_table(wm), ""]
    else:
        lines.append("")
    return figures, lines


FINITE_SIZE_FIGURE = "finite_size.png"


def finite_size_section(results: dict, out: Path, figures: list) -> list[str]:
    """Figure and Markdown of the analysis 'finite_size' (:class:`study.analysis.FiniteSize`; it runs
    when the campaign's runs differ in N): the table of exponents, minimum local exponent and
    steepening onset per N and r, and the trends with the box."""
    from study import plots_finite_size

    if "finite_size" not in results:
        return []
    fs = results["finite_size"]
    plots.save(plots_finite_size.plot_finite_size(fs, PAPER["decay_exponent"]), out / FINITE_SIZE_FIGURE)
    figures.append(
        (
            FINITE_SIZE_FIGURE,
            "Finite size: (a) the local exponent of <E> for every N (colour) and r (line style), circles "
            "at the steepening onset; (b) the exponent fitted in each window against L / lambda_c, with "
            "jackknife errors, the paper's exponents (grey) and -d/2 = -1 (dotted); (c) the onset "
            f"tau_steep against L / d with the fitted power law. Method: {fs.method()}.",
        )
    )
    wins = fs.windows
    head = " | ".join(f"exponent tau {lo:g}-{hi:g}" for lo, hi in wins)
    lines = [
        "## Exponent against system size",
        "",
        f"Method: {fs.method()}.",
        "",
        f"| r | N | L / d | L / lambda_c | seeds | {head} | -alpha_min (at tau) | tau_steep |",
        "|---|---|---|---|---|" + "---|" * len(wins) + "---|---|",
    ]
    for case, d in fs.by_size:
        ex = " | ".join(
            f"{format_value(float(d['window_exponent'][k]), '.3f')} +- "
            f"{format_value(float(d['window_exponent_err'][k]), '.3f')}"
            for k in range(len(wins))
        )
        ts, te = float(d["tau_steep"]), float(d["tau_steep_err"])
        lines.append(
            f"| {float(case['restitution']):g} | {int(case['n_particles'])} | {float(d['box_length']):.0f} | "
            f"{format_value(float(d['box_over_lambda_c']))} | {int(d['n_seeds'])} | {ex} | "
            f"{format_value(-float(d['alpha_min']), '.3f')} ({format_value(float(d['tau_alpha_min']))}) | "
            + format_onset(ts, te, int(d["n_seeds"]))
            + " |"
        )
    lines += [
        "",
        "| r | tau_steep ~ L^z: z | " + " | ".join(f"d/L -> 0, tau {lo:g}-{hi:g}" for lo, hi in wins) + " |",
    ]
    lines.append("|---|---|" + "---|" * len(wins))
    for (r, _nu), tr in fs.trends.items():
        z = f"{format_value(tr['z'], '.2f')} +- {format_value(tr['z_err'], '.2f')}"
        ext = " | ".join(
            f"{format_value(e['exponent_inf'], '.3f')} +- {format_value(e['exponent_inf_err'], '.3f')}"
            for e in tr["extrapolated"]
        )
        lines.append(f"| {r:g} | {z} | {ext} |")
    lines += [
        "",
        "z: least squares of ln tau_steep against ln L weighted by the jackknife errors (z = 2: the onset "
        "moves with the box as a length growing like tau^(1/2) would reach it). d/L -> 0: each window's "
        "exponent extrapolated linearly in d/L (with two sizes, the line through them). The 2D "
        "prediction of the coarsening regime is -d/2 = -1 (Brito & Ernst, EPL 43 (1998) 497; Nie, "
        "Ben-Naim & Chen, PRL 89 (2002) 204301).",
        "",
    ]
    return lines


def _psi6_snapshot_figure(path: Path, title: str):
    """Disks coloured by |psi6| at the taus where both the snapshot probe (positions) and the order
    probe (``psi6_snapshot``) kept a field (same sample rule, so equal actual taus); disks with fewer
    than ``min_neighbours`` neighbours (``psi6_snapshot_neighbours``) grey. None without the data."""
    import xarray as xr

    if not path.exists():
        return None
    with xr.open_dataset(path, engine="netcdf4") as run:
        if "snapshot_z" in run and "q6_snapshot" in run:
            return _q6_slab_figure(run, title)
        if "snapshot_x" not in run or "psi6_snapshot" not in run:
            return None
        st = np.asarray(run["snapshot_tau"].values, dtype=float)
        ot = np.asarray(run["order_snapshot_tau"].values, dtype=float)
        pairs = [
            (i, int(np.flatnonzero(np.isclose(ot, t, rtol=1e-12, atol=0.0))[0]))
            for i, t in enumerate(st)
            if np.isfinite(t) and np.isclose(ot, t, rtol=1e-12, atol=0.0).any()
        ]
        if not pairs:
            return None
        i, j = (np.array(x, dtype=int) for x in zip(*pairs))
        xs, ys = run["snapshot_x"].values[i], run["snapshot_y"].values[i]
        psi = np.asarray(run["psi6_snapshot"].values[j], dtype=float)
        if "psi6_snapshot_neighbours" in run:  # |psi6| of a disk with 1-2 neighbours says nothing
            mn = (
                int(run["crystalline_fraction"].attrs.get("min_neighbours", 5))
                if "crystalline_fraction" in run
                else 5
            )
            psi = np.where(run["psi6_snapshot_neighbours"].values[j] >= mn, psi, np.nan)
        L, d = _box_geometry(run)
    return plots_structure.plot_psi6_snapshots(st[i], xs, ys, psi, L, d, title=title)


def _matching_snapshots(run, order_tau_var: str):
    """Index pairs (snapshot, order snapshot) with the same actual tau."""
    st = np.asarray(run["snapshot_tau"].values, dtype=float)
    ot = np.asarray(run[order_tau_var].values, dtype=float)
    return [
        (i, int(np.flatnonzero(np.isclose(ot, t, rtol=1e-12, atol=0.0))[0]))
        for i, t in enumerate(st)
        if np.isfinite(t) and np.isclose(ot, t, rtol=1e-12, atol=0.0).any()
    ]


def _q6_slab_figure(run, title: str, slab_diameters: float = 2.0):
    """Spheres of the slab ``|z - L/2| < slab_diameters d / 2`` coloured by q6 (Steinhardt), at the taus
    where the snapshot and order probes both kept a field; spheres with fewer neighbours within the
    cutoff than ``min_neighbours`` grey (the q6 of a few bonds is large and says little)."""
    pairs = _matching_snapshots(run, "order_snapshot_tau")
    if not pairs:
        return None
    i, j = (np.array(x, dtype=int) for x in zip(*pairs))
    L, d = _box_geometry(run)
    z = np.asarray(run["snapshot_z"].values[i], dtype=float)
    sel = np.abs(z - 0.5 * L) < 0.5 * slab_diameters * d
    q = np.asarray(run["q6_snapshot"].values[j], dtype=float)
    if "q6_snapshot_neighbours" in run:
        mn = (
            int(run["crystalline_fraction"].attrs.get("min_neighbours", 7))
            if "crystalline_fraction" in run
            else 7
        )
        q = np.where(run["q6_snapshot_neighbours"].values[j] >= mn, q, np.nan)
    xs = np.where(sel, run["snapshot_x"].values[i], np.nan)
    ys = np.where(sel, run["snapshot_y"].values[i], np.nan)
    st = np.asarray(run["snapshot_tau"].values, dtype=float)
    return plots_structure.plot_psi6_snapshots(
        st[i], xs, ys, q, L, d, title=title, label=r"$q_6$ (Steinhardt), slab $|z - L/2| < d$"
    )


def _flow_field_figure(path: Path, title: str):
    """The coarse-grained velocity field (``flow_snapshot_ux/uy``) at its finite taus; None without it."""
    import xarray as xr

    if not path.exists():
        return None
    with xr.open_dataset(path, engine="netcdf4") as run:
        if "flow_snapshot_ux" not in run:
            return None
        taus = np.asarray(run["flow_snapshot_tau"].values, dtype=float)
        keep = np.flatnonzero(np.isfinite(taus))
        if keep.size == 0:
            return None
        ux, uy = run["flow_snapshot_ux"].values[keep], run["flow_snapshot_uy"].values[keep]
        L, _ = _box_geometry(run)
        if ux.ndim == 4:  # spheres: (snapshot, box_z, box_y, box_x); the plane of boxes at z = L/2
            k = ux.shape[1] // 2
            ux, uy = ux[:, k], uy[:, k]
    return plots_structure.plot_flow_field(taus[keep], ux, uy, L, title=title)


# ---- beyond the paper (issue 11): one function per topic, each adds its figures and returns its text --
def _flow_verdict(excess: float, flow: float) -> str:
    """Whether the Haff excess ``<E>/E_Haff - 1`` at the departure is flow energy ``flow/E_Haff``."""
    if not (np.isfinite(excess) and np.isfinite(flow)) or excess == 0:
        return "cannot be decided (no departure within the data)"
    share = flow / excess
    if share > 1.2:
        return (
            f"is flow energy (flow / excess = {share:.2f}): the flow more than accounts for it, the "
            "thermal energy lies below Haff's law"
        )
    if share >= 0.8:
        return f"is flow energy (flow / excess = {share:.2f})"
    if share <= 0.2:
        return (
            f"is not flow energy (flow / excess = {share:.2f}): the thermal energy itself lies "
            "above Haff's law"
        )
    return f"is partly flow energy (flow / excess = {share:.2f})"


def _flow_section(results: dict, out: Path, figures: list, dimension: int = 2) -> list[str]:
    """Flow against thermal energy, shear/sound spectra with k_c, and the verdict on the early Haff
    departure (analysis ``flow``)."""
    if "flow" not in results:
        return []
    flow = results["flow"]
    plots.save(plots_structure.plot_flow_energy(flow), out / "flow_energy.png")
    plots.save(plots_structure.plot_spectra(flow), out / "flow_spectra.png")
    figures.append(
        (
            "flow_energy.png",
            "Flow against thermal energy: left, E (solid), thermal (dashed) and flow energy (dotted), "
            "fractions of K(0), ensemble means with standard-error bands, and Haff's law; right, "
            "<E>/E_Haff - 1, flow/E_Haff and thermal/E_Haff - 1 (circles: the Haff departure).",
        )
    )
    figures.append(
        (
            "flow_spectra.png",
            "Shear (top) and sound (bottom) spectra of the momentum density in units of "
            "equipartition (1: no flow) at a few tau; dashed red line: the critical wavenumber k_c of "
            "the shear instability of the homogeneous cooling state (shear modes with k < k_c grow).",
        )
    )
    if dimension == 3:
        theory = (
            "zeta = (1 - r^2)/(3 t_E) and the Enskog shear viscosity of hard spheres (first Sonine "
            "approximation, Chapman & Cowling): k_c d = 8 nu sqrt(6 (1 - r^2) g(nu) / (5 pi F3(nu))), "
            "F3 = (1/g)(1 + 8 nu g/5)^2 + 768 nu^2 g/(25 pi), g the Carnahan-Starling contact value "
            "(study/hydro.py; elastic transport coefficients). Spectra in units of equipartition: the "
            "shear spectrum over 2E/3 (two components), the sound spectrum over E/3."
        )
    else:
        theory = (
            "zeta = (1 - r^2)/(2 t_E) and the Enskog shear viscosity of disks (Gass 1971): "
            "k_c d = 4 nu sqrt((1 - r^2) g(nu) / (pi F(nu))), F = 1/g + 2 nu + (1 + 8/pi) nu^2 g "
            "(study/hydro.py; elastic transport coefficients)."
        )
    lines = [
        "## Flow and the shear instability",
        "",
        "Linear hydrodynamics of the homogeneous cooling state: the shear modes of the flow grow "
        "against the thermal energy when k < k_c, k_c^2 = rho zeta / (2 eta) (Goldhirsch & Zanetti "
        "1993; van Noije & Ernst, Granular Matter 1 (1998) 57), with the cooling rate of Haff's law "
        + theory,
        "",
        "| case | k_c d | lambda_c / d | shear shells below k_c | Haff departure tau | "
        "<E>/E_Haff - 1 | flow/E_Haff | thermal/E_Haff - 1 | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for case, d in flow.per_case:
        k = d["wavenumber"].values
        kc = float(d["critical_wavenumber"])
        ex, fl, th = (
            float(d[v]) for v in ("excess_at_departure", "flow_at_departure", "thermal_excess_at_departure")
        )
        lines.append(
            f"| {case_label(case)} | {format_value(kc)} | {format_value(float(d['critical_wavelength']))} | "
            f"{int(np.sum(k < kc))} of {k.size} | {format_value(float(d['departure_tau']))} | "
            f"{format_value(ex, '.4f')} | {format_value(fl, '.4f')} | {format_value(th, '.4f')} | "
            f"{_flow_verdict(ex, fl)} |"
        )
    lines += [
        "",
        f"The departure is taken at the tau from which |<E>/E_Haff - 1| > {100 * flow.threshold:g} % at "
        "every later sample. If the excess energy were held by the flow, flow/E_Haff would equal "
        "<E>/E_Haff - 1 and the thermal energy would follow Haff's law.",
        "",
    ]
    return lines


def _cluster_structure_section(results: dict, out: Path, figures: list) -> list[str]:
    """Weight and number averages, n(M), and the cutoff-sensitivity table (analysis ``cluster_sizes``)."""
    if "cluster_sizes" not in results:
        return []
    sizes = results["cluster_sizes"]
    plots.save(plots_structure.plot_cluster_sizes(sizes, results.get("clusters")), out / "cluster_sizes.png")
    figures.append(
        (
            "cluster_sizes.png",
            "Cluster sizes: left, weight-average M_w = sum M^2 n(M) / N (solid) beside the number "
            "average <M> (dashed), standard-error bands; then per case n(M), the number of clusters "
            "per integer size in log bins, at a few tau.",
        )
    )
    lines = ["## Cluster-cutoff sensitivity", ""]
    if not sizes.has_cutoffs:
        return lines + [
            "The runs have one cutoff S only. For the table of <M>, M_w and M_max at S = 0.05, 0.1 "
            "and 0.2 set `[probes.clusters] S = [0.1, 0.05, 0.2]` in the campaign spec (the first value "
            "is the cutoff of the paper's variables).",
            "",
        ]
    for case in sizes.cases:
        rows = sizes.cutoff_table(case)
        lines += [f"**{case_label(case)}**", "", "| tau | S | <M> | M_w | M_max |", "|---|---|---|---|---|"]
        lines += ["| " + " | ".join(format_value(x) for x in row) + " |" for row in rows]
        lines.append("")
    return lines


def _order_section(results: dict, out: Path, figures: list) -> list[str]:
    """psi6_mean (disks) or q6_mean (spheres) and the crystalline fraction against tau (analysis
    ``order``)."""
    if "order" not in results:
        return []
    order = results["order"]
    o = order.options
    if getattr(order, "order_parameter", "psi6") == "q6":
        plots.save(plots_structure.plot_order(order), out / "order_q6.png")
        figures.append(
            (
                "order_q6.png",
                "Bond-orientational order of the spheres (Steinhardt, Nelson & Ronchetti, PRB 28 (1983) "
                "784): mean local q6 (left; fcc 0.575, hcp 0.485, about 1/sqrt(n) for n random bonds) and "
                f"the fraction of spheres with at least {o.get('min_neighbours', '?')} solid-like bonds, "
                f"q6(i).q6(j) > {o.get('threshold', '?')} over the neighbours within "
                f"{o.get('cutoff', '?')} d (right; ten Wolde, Ruiz-Montero & Frenkel, Faraday Discuss. "
                "104 (1996) 93); standard-error bands over seeds.",
            )
        )
        return []
    plots.save(plots_structure.plot_order(order), out / "order_psi6.png")
    figures.append(
        (
            "order_psi6.png",
            "Bond-orientational order (the crystalline cores of Fig. 3, quantified): mean |psi6| "
            f"(left) and the fraction of disks with |psi6| > {o.get('threshold', '?')} and at least "
            f"{o.get('min_neighbours', '?')} neighbours within {o.get('cutoff', '?')} d (right); "
            "standard-error bands over seeds. A disk with one neighbour has |psi6| = 1, so the mean "
            "|psi6| of a gas is not small; the crystalline fraction (enough neighbours) is the measure "
            "of crystalline cores.",
        )
    )
    return []


def _structure_snapshot_figures(
    directory: Path, ds, out: Path, figures: list, dimension: int = 2
) -> list[str]:
    """Snapshots coloured by |psi6| (spheres: a slab coloured by q6) and the coarse-grained velocity
    field, one run per restitution."""
    for rv, path in _snapshot_runs(directory, ds):
        stem = path.stem[:12]
        if dimension == 3:
            rows = (
                (
                    _psi6_snapshot_figure,
                    f"q6: r = {rv:g}, run {stem}",
                    f"snapshots_q6_r{rv:g}.png",
                    f"Spheres of the slab |z - L/2| < d coloured by q6 (r = {rv:g}, run `{stem}`) at the "
                    "taus of Fig. 1; grey: fewer neighbours within the cutoff than the order probe's "
                    "min_neighbours (q6 of a few bonds is large and says little).",
                ),
                (
                    _flow_field_figure,
                    f"flow field (plane z = L/2): r = {rv:g}, run {stem}",
                    f"flow_field_r{rv:g}.png",
                    f"Coarse-grained velocity field in the plane of boxes at z = L/2 (r = {rv:g}, run "
                    f"`{stem}`): the z component of the vorticity in units of its rms (colour) and the "
                    "in-plane velocity averaged over blocks of boxes (arrows).",
                ),
            )
        else:
            rows = (
                (
                    _psi6_snapshot_figure,
                    f"|psi6|: r = {rv:g}, run {stem}",
                    f"snapshots_psi6_r{rv:g}.png",
                    f"Disks coloured by |psi6| (r = {rv:g}, run `{stem}`) at the taus of Fig. 1; grey: "
                    "fewer neighbours than the order probe's min_neighbours (the |psi6| of a disk with "
                    "one neighbour is 1 and says nothing about order).",
                ),
                (
                    _flow_field_figure,
                    f"flow field: r = {rv:g}, run {stem}",
                    f"flow_field_r{rv:g}.png",
                    f"Coarse-grained velocity field (r = {rv:g}, run `{stem}`): vorticity in units of its "
                    "rms (colour) and the velocity averaged over blocks of boxes (arrows).",
                ),
            )
        for make, title, name, caption in rows:
            fig = make(path, title)  # one figure alive at a time
            if fig is not None:
                plots.save(fig, out / name)
                figures.append((name, caption))
    return []


# ---- P(C): Fig. 6 and the goodness of fit (Luding 2002, Sec. 3.4) -------------------------------
def _collision_count_figures(pc, out: Path) -> list[tuple[str, str]]:
    """Fig. 6 per case: P(C) per unit C with all bins and the three models."""
    figures = []
    for case in pc.cases:
        name = f"fig6_collision_counts_{_slug(case)}.png"
        plots.save(plots.plot_collision_counts(pc, case), out / name)
        figures.append(
            (
                name,
                f"Fig. 6 analogue ({case_label(case)}): P(C) per unit C (pooled fraction per bin / bin "
                "width) against C/dt, dt the counting window; every occupied bin is drawn (C = 0 in the "
                "semi-log panel only). Dashed: Poisson (Eq. (4), sign typo fixed), dotted: Eq. (5) with "
                "maximum-likelihood chi, dash-dot: the free power law (C + c0)^-s, each as its bin "
                "probability / bin width on the same bins.",
            )
        )
    return figures


def _collision_count_section(results: dict) -> list[str]:
    """The goodness of fit of Poisson, Eq. (5) and the free power law per tau, and the overflow."""
    if "pc" not in results:
        return []
    from study.analysis.collision_counts import OVERFLOW_WARNING
    from study.analysis.tables import format_value as fv

    pc = results["pc"]
    lines = [
        "## P(C): goodness of fit",
        "",
        "Per tau of Fig. 6 and case: the counting window dt, the Poisson mean chi dt, the largest count "
        "with data, the KS distance of each model (largest CDF difference at the bin edges), the "
        "log-likelihood ratio per particle ln L_Poisson - ln L_Eq.(5) (< 0: Eq. (5) fits better; times "
        "the particles pooled, the log of the likelihood ratio) and the free exponent s of (C + c0)^-s "
        "(Eq. (5): s = 2).",
        "",
    ]
    for case, d in sorted(pc.per_case, key=lambda cd: -cd[0].get("restitution", 0.0)):
        lines += [
            f"**{case_label(case)}**: Poisson -> Eq. (5) at tau = {fv(d['crossover_tau'].values)}, "
            f"Poisson -> (C + c0)^-s at tau = {fv(d['crossover_tau_free'].values)}",
            "",
            "| tau | dt (s) | chi dt | max C | KS Poisson | KS Eq.(5) | KS free | ln L_P - ln L_5 | s "
            "| chi |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for k in pc.plot_tau_index:
            row = [fv(d["tau"].values[k]), fv(d["dt"].values[k]), fv(d["mean_count"].values[k])]
            row.append(fv(d["max_count"].values[k], ".0f"))
            row += [fv(d[v].values[k], ".3f") for v in ("ks_poisson", "ks_power", "ks_free")]
            s = float(d["free_exponent"].values[k])
            # at the fit's upper bound (s = 50) the power law imitates a narrow peak: not a power law
            row += [fv(d["log_lr_poisson_power"].values[k]), ">= 50 (bound)" if s >= 49.9 else fv(s)]
            row.append(fv(d["chi"].values[k]))
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    if not pc.has_overflow:
        lines += [
            "Overflow: none. The histograms have no overflow bin: their bins cover every count the "
            "engine's 32-bit counters can hold (unit bins, then bins half a Poisson standard deviation "
            "wide, then log-spaced up to 2^32).",
            "",
        ]
    else:
        warn = pc.overflow_warnings(OVERFLOW_WARNING)
        worst = max(float(d["max_overflow_fraction"].values) for _, d in pc.per_case)
        if warn:
            lines += [
                f"**Warning: the overflow bin C >= count_max holds more than {OVERFLOW_WARNING:g} of the "
                "particles; the tail of P(C) is cut by the setting count_max, not by physics:**",
                "",
            ]
            lines += [f"- {case_label(c)}: {f:.2g} at tau = {t:.3g}" for c, f, t in warn]
            lines.append("")
        else:
            lines += [
                f"Overflow: the overflow bin holds at most {worst:.2g} of the particles (<= "
                f"{OVERFLOW_WARNING:g} everywhere).",
                "",
            ]
    return lines


# ---- the TC-elastic fraction (Luding 2002, Sec. 2.3 and Sec. 3.4) ---------------------------------
def _tc_fraction_section(results: dict, out: Path, dimension: int = 2) -> list[str]:
    """How small the fraction of collisions made elastic by the TC model stays."""
    if "tc_elastic" not in results:
        return []
    from study import plots_counts
    from study.analysis.tables import format_value as fv

    tcf = results["tc_elastic"]
    name = "tc_elastic_fraction.png"
    plots.save(plots_counts.plot_tc_fraction(tcf), out / name)
    lines = [
        "## TC-elastic fraction",
        "",
        'The paper: "only a very small number of particles will be affected by the TC model" (Sec. '
        "3.4). Measured: the fraction of the collisions of each sample interval that the TC model made "
        f"elastic (the time since the last collision of one of the two {particles(dimension)} was at most "
        "tc), mean over "
        "the seeds.",
        "",
        "| case | largest seed mean | at tau | largest single seed | of all collisions |",
        "|---|---|---|---|---|",
    ]
    for case, d in sorted(tcf.per_case, key=lambda cd: -cd[0].get("restitution", 0.0)):
        lines.append(
            f"| {case_label(case)} | {fv(d['max_mean'].values, '.2g')} | {fv(d['max_mean_tau'].values)} | "
            f"{fv(d['max_any'].values, '.2g')} | {fv(d['overall'].values, '.2g')} |"
        )
    lines += [
        "",
        f"![{name}]({name})",
        "",
        "TC-elastic fraction of each sample interval's collisions against tau (seed mean; band: "
        "standard error; dotted: the fraction of all collisions up to the last sample).",
        "",
    ]
    return lines


# ---- velocity statistics against van Noije & Ernst (1998) ------------------------------------------
def _velocity_section(results: dict, out: Path, dimension: int = 2) -> list[str]:
    """Sonine a2, a3 against the homogeneous cooling state and P(c) against the Maxwellian."""
    if "velocity" not in results:
        return []
    from study import plots_counts
    from study.analysis.tables import format_value as fv

    vel = results["velocity"]
    lo, hi = vel.tau_window
    plots.save(plots_counts.plot_sonine(vel), out / "velocity_sonine.png")
    plots.save(plots_counts.plot_speed_distribution(vel), out / "velocity_distribution.png")
    departure = {}
    if "haff" in results:
        departure = {tuple(c.items()): float(d["departure_tau"].values) for c, d in results["haff"].per_case}
    if dimension == 3:
        defs = "a2 = <c^4>/(15/4) - 1, a3 = 1 + 3 a2 - <c^6>/(105/8) (3D)"
        theory = "16(1 - r)(1 - 2r^2)/(81 - 17r + 30r^2(1 - r)) in 3D"
        maxwell = "4c^2 exp(-c^2)/sqrt(pi)"
        s2 = "S2(x) = x^2/2 - 5x/2 + 15/8"
    else:
        defs = "a2 = <c^4>/2 - 1, a3 = -<c^6>/6 + 3<c^4>/2 - 2 (2D)"
        theory = "16(1 - r)(1 - 2r^2)/(57 - 25r + 30r^2(1 - r)) in 2D"
        maxwell = "2c exp(-c^2)"
        s2 = "S2(x) = x^2/2 - 2x + 1"
    lines = [
        "## Velocity distribution: Sonine coefficients",
        "",
        f"{defs} of the reduced velocity c = (v - u)/v_T. "
        f"Homogeneous-regime value: each seed's mean over the samples with {lo:g} <= tau <= {hi:g} "
        "(after the initial Maxwellian has relaxed, before clustering), then the mean over the seeds; "
        "+- its standard error over the seeds. Theory: the first Sonine approximation of van Noije & "
        f"Ernst, Granular Matter 1 (1998) 57, a2 = {theory} "
        "(a3 = 0); 'dev.' is (ours - theory) in standard errors.",
        "",
        f"| case | a2 ({lo:g} <= tau <= {hi:g}) | a2 theory | dev. | a3 | Haff departure tau |",
        "|---|---|---|---|---|---|",
    ]
    for case, d in sorted(vel.per_case, key=lambda cd: -cd[0].get("restitution", 0.0)):
        lines.append(
            f"| {case_label(case)} | {fv(d['a2_homogeneous'].values, '.4f')} +- "
            f"{fv(d['a2_homogeneous_sem'].values, '.1g')} | {fv(d['a2_theory'].values, '.4f')} | "
            f"{fv(d['a2_deviation'].values, '.2g')} | {fv(d['a3_homogeneous'].values, '.4f')} +- "
            f"{fv(d['a3_homogeneous_sem'].values, '.1g')} | {fv(departure.get(tuple(case.items())))} |"
        )
    lines += [
        "",
        "![velocity_sonine.png](velocity_sonine.png)",
        "",
        "a2(tau) and a3(tau), seed mean (band: standard error); dashed: van Noije & Ernst (1998) per "
        f"case; grey: the window {lo:g} <= tau <= {hi:g} of the homogeneous-regime average.",
        "",
        "![velocity_distribution.png](velocity_distribution.png)",
        "",
        "P(c) of the reduced speed at selected tau (ensemble mean), log-linear to show the high-energy "
        f"tail, with the Maxwellian {maxwell} and its first Sonine correction {maxwell}[1 + a2 "
        f"S2(c^2)], {s2}, with the theoretical a2; below, the ratio to the Maxwellian.",
        "",
    ]
    return lines


def report_campaign(directory) -> Path:
    """Write figures and ``report.md`` into ``directory/report``; return the path of report.md."""
    from study.ensemble import open_ensemble

    directory = Path(directory)
    out = directory / REPORT_DIR
    out.mkdir(parents=True, exist_ok=True)
    ds = open_ensemble(directory)
    results = run_campaign_analyses(ds, directory)
    write_analysis(results, directory / ANALYSIS_FILE, ensemble=ds, program="study report")
    counts = realization_counts(ds)
    table = format_table(summary_rows(results), markdown=True, counts=counts)
    dim = campaign_dimension(ds)
    word = particles(dim)

    figures: list[tuple[str, str]] = []  # (file name, caption)
    for rv, path in _snapshot_runs(directory, ds):
        fig = _snapshot_figure(path, f"r = {rv:g}, run {path.stem[:12]}")
        if fig is not None:
            name = f"fig1_snapshots_r{rv:g}.png"
            plots.save(fig, out / name)
            if dim == 3:
                caption = (
                    f"Fig. 1 analogue for spheres (r = {rv:g}, run `{path.stem[:12]}`): top, the spheres "
                    "of the slab |z - L/2| < d seen along z; bottom, the projection of all spheres onto "
                    "the x-y plane; coloured by their collision rate over the window before the "
                    "snapshot, log scale from 0.04 to 1 times t_E^-1(0) (the paper's 10-250 s^-1 "
                    "relative to its t_E^-1(0) = 258 s^-1)."
                )
            else:
                caption = (
                    f"Fig. 1 analogue (r = {rv:g}, run `{path.stem[:12]}`): disks "
                    "coloured by their collision rate over the sample interval before the "
                    "snapshot, log scale 10-250 s^-1 (paper: blue ~10, green-yellow ~50, "
                    "red ~250 s^-1)."
                )
            figures.append((name, caption))
    if "haff" in results:
        plots.save(plots.plot_energy(results["haff"]), out / "fig2_energy.png")
        figures.append(
            (
                "fig2_energy.png",
                "Fig. 2 analogue: left, ensemble-mean E(tau) (bands: "
                "standard error over seeds) with Haff's law Eq. (3), circles mark the "
                f"departure (|E/E_Haff - 1| > {100 * results['haff'].threshold:g} % from "
                "then on); right, t_E(0)/t_n (mean rate over each sample interval) with "
                "sqrt(E_Haff) = 1/(1 + tau).",
            )
        )
    if "rdf" in results:
        plots.save(plots.plot_pair_correlation(results["rdf"]), out / "fig4_pair_correlation.png")
        marks = (
            "dotted lines at 1, sqrt(3), 2 (triangular order)."
            if dim == 2
            else "dotted lines at the fcc peaks "
            + ", ".join(f"{x:.3f}" for x in FCC_PEAKS)
            + ", dash-dot at the peaks of hcp only "
            + ", ".join(f"{x:.3f}" for x in sorted(set(HCP_PEAKS) - set(FCC_PEAKS)))
            + " (touching spheres; r/d)."
        )
        figures.append(
            (
                "fig4_pair_correlation.png",
                "Fig. 4 analogue: ensemble-mean g(r/d) at selected tau; " + marks,
            )
        )
    if "clusters" in results:
        plots.save(plots.plot_clusters(results["clusters"]), out / "fig5_clusters.png")
        figures.append(
            (
                "fig5_clusters.png",
                "Fig. 5 analogue: mean cluster size <M> (number "
                "average over clusters, cut-off (1 + S) d) and largest cluster M_max; "
                "bands: standard error over seeds.",
            )
        )
    if "pc" in results:
        figures += _collision_count_figures(results["pc"], out)

    decay_figures, decay_lines = decay_exponent_section(results, out, counts, dimension=dim)
    figures += decay_figures
    decay_lines += finite_size_section(results, out, figures)
    structure: list[str] = []  # beyond the paper (issue 11)
    structure += _flow_section(results, out, figures, dimension=dim)
    structure += _cluster_structure_section(results, out, figures)
    structure += _order_section(results, out, figures)
    structure += _structure_snapshot_figures(directory, ds, out, figures, dimension=dim)

    decay_rule = results["decay"].window_rule() if "decay" in results else "(no energy data)"
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    if dim == 3:
        head = [
            "Inelastic hard spheres in 3D. The paper is 2D: the numbers of its 2D system in the 'paper' "
            "column are shown for orientation; the decay exponent is compared with the 3D "
            "prediction of the clustering regime, E ~ t^(-d/2) = t^(-3/2) (Brito & Ernst, EPL 43 "
            "(1998) 497; Nie, Ben-Naim & Chen, PRL 89 (2002) 204301).",
            "",
        ]
        enskog = [
            "- t_E^-1(0) = 24 nu g(nu) vbar0 / (sqrt(pi) d), Carnahan-Starling g(nu) = (1 - nu/2)/"
            "(1 - nu)^3, vbar = sqrt(2K/(3Nm)); tau = (1 - r^2) t / (6 t_E(0)) and Haff's law "
            "E = (1 + tau)^-2 (solver/scene.py).",
        ]
    else:
        head = []
        enskog = [
            "- t_E^-1(0) = 8 nu g(nu) vbar0 / (sqrt(pi) d), g(nu) = (1 - 7nu/16)/(1 - nu)^2. For the "
            "paper's parameters this gives 257.985 s^-1; the paper prints 258.05 (0.03 % higher, "
            "probably rounding).",
        ]
    peaks = "" if dim == 2 else " The fcc and hcp peak positions are listed beside them."
    lines = [
        "# coolgas campaign report",
        "",
        f"Campaign directory `{directory.resolve().name}`, {ds.sizes['realization']} finished runs, "
        f"generated {now}. Reference: S. Luding, C. R. Physique 3 (2002) 153-161.",
        "",
        *head,
        "## Our numbers beside the paper's",
        "",
        table,
        "## Definitions",
        "",
        *enskog,
        "- Haff departure: smallest tau from which |<E>/E_Haff - 1| exceeds the threshold at every "
        "later sample, interpolated in log tau (resolution: the sample grid); +- is the spread of "
        "the single-seed values.",
        f"- Decay exponent: least-squares slope of log <E> against log tau {decay_rule}; "
        "+- is the delete-one-seed jackknife error, 'fit' the least-squares error of the slope.",
        "- <M>: number-average cluster size N / (number of clusters); M_max: largest cluster; "
        f"bonds between {word} closer than (1 + S) d (S = 0.1 unless the campaign sets it).",
        "- g(r/d) peaks: local maxima (prominence >= 0.2) of the ensemble-mean g at the last tau, "
        "parabola-refined." + peaks,
        "- P(C): binned maximum likelihood of Poisson (measured mean where the counting window is the "
        "sample interval, else fitted), Eq. (5) normalised over C = 0, 1, ... (fitted chi) and the free "
        "power law (C + c0)^-s; the crossover is the smallest tau from which Eq. (5) has the "
        "higher log-likelihood at every later sample (see the P(C) section below).",
        "",
        *decay_lines,
        *structure,
        "## Figures",
        "",
    ]
    for name, caption in figures:
        lines += [f"![{name}]({name})", "", caption, ""]
    if not figures:
        lines += ["(no figures: the campaign has none of the probes they need)", ""]
    lines += _collision_count_section(results)
    lines += _tc_fraction_section(results, out, dimension=dim)
    lines += _velocity_section(results, out, dimension=dim)
    return atomic_write_text(out / layout.REPORT_FILE, "\n".join(lines))

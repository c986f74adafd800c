"""The dimension of a campaign (2: disks, 3: spheres) as the analyses, figures and report need it.

Run files carry the attribute ``dimension`` (2D files written before scenes had a dimension do not: they
are 2D). An ensemble of runs of one dimension has it as a shared attribute; a campaign that mixes
dimensions has it per run, and an analysis of such an ensemble is refused (its cases would mix laws).
"""

from __future__ import annotations

import math

import numpy as np

#: Words of the report that follow the dimension.
PARTICLE_WORD = {2: "disk", 3: "sphere"}


def _dimensions_from_t_E0(ds) -> set[int] | None:
    """The dimension of each realization recognised from its ``t_E0`` (the Enskog time of the 2D and
    the 3D formula differ by far more than round-off), or None when the coordinates needed are absent
    or a value matches neither (polydisperse scenes use the mean diameter)."""
    from solver.scene import enskog_rate

    coords = getattr(ds, "coords", {})
    if not all(k in coords for k in ("t_E0", "packing_fraction", "vbar0", "diameter")):
        return None
    found = set()
    cols = (
        np.atleast_1d(np.asarray(ds[k].values, dtype=float))
        for k in ("t_E0", "packing_fraction", "vbar0", "diameter")
    )
    for t, nu, vbar, d in zip(*cols, strict=True):
        match = [dim for dim in (2, 3) if math.isclose(1.0 / t, enskog_rate(nu, vbar, d, dim), rel_tol=1e-9)]
        if len(match) != 1:
            return None
        found.add(match[0])
    return found


def campaign_dimension(ds) -> int:
    """2 or 3: the ``dimension`` of every run of the ensemble ``ds`` (a shared attribute, a per-run
    coordinate or variable, or absent: 2). ValueError for a mix of dimensions or another value.

    Without the attribute (the ensemble keeps only the attributes on which all runs agree, so a
    campaign that mixes dimensions loses it) the dimension of each run is recognised from its
    ``t_E0``, so that a mix is refused rather than read as 2D."""
    if "dimension" in getattr(ds, "coords", {}) or "dimension" in getattr(ds, "data_vars", {}):
        values = np.unique(np.asarray(ds["dimension"].values).ravel())
    elif "dimension" in ds.attrs:
        values = np.atleast_1d(np.asarray(ds.attrs["dimension"])).ravel()
    else:
        values = sorted(_dimensions_from_t_E0(ds) or {2})
    dims = sorted({int(v) for v in values})
    if len(dims) != 1 or dims[0] not in (2, 3):
        raise ValueError(
            f"the ensemble's runs have dimension {dims}: an analysis needs runs of one dimension, 2 or 3 "
            "(analyse 2D and 3D runs as separate campaigns or selections)"
        )
    return dims[0]


def decay_prediction(dimension: int) -> float:
    """The exponent alpha of the late-time decay E ~ t^-alpha predicted in the clustering regime,
    ``alpha = d/2`` (1 in 2D, 3/2 in 3D): Brito & Ernst, Europhys. Lett. 43 (1998) 497 (the vortex
    regime); Nie, Ben-Naim & Chen, Phys. Rev. Lett. 89 (2002) 204301 (the Burgers-like
    clustering regime)."""
    return dimension / 2.0


def particles(dimension: int, plural: bool = True) -> str:
    """ "disks" / "spheres" (or the singular)."""
    w = PARTICLE_WORD[int(dimension)]
    return w + "s" if plural else w


def prediction_text(dimension: int) -> str:
    """The comparison column of a decay exponent in 3D: the predicted ``-d/2``."""
    return f"{-decay_prediction(dimension):g} (prediction -d/2; Brito & Ernst 1998, Nie et al. 2002)"


#: Peak positions of g(r) of touching spheres (nearest-neighbour distance d), in d: fcc has a shell at
#: sqrt(n) d for every n (1, 1.414, 1.732, 2, ...), ideal hcp (c/a = sqrt(8/3)) at r^2/d^2 = 1, 2, 8/3,
#: 3, 11/3, 4, ...: 1.633 and 1.915 d are hcp (and random stacking) only. Coordination numbers of the
#: shells: fcc 12, 6, 24, 12; hcp 12, 6, 2, 18, 12, 6.
FCC_PEAKS = tuple(float(x) for x in np.sqrt([1.0, 2.0, 3.0, 4.0]))
HCP_PEAKS = tuple(float(x) for x in np.sqrt([1.0, 2.0, 8.0 / 3.0, 3.0, 11.0 / 3.0, 4.0]))


def crystal_peaks_text() -> str:
    """The fcc and hcp peak positions (in d) as text."""
    return (
        "fcc "
        + ", ".join(f"{x:.3f}" for x in FCC_PEAKS)
        + "; hcp "
        + ", ".join(f"{x:.3f}" for x in HCP_PEAKS)
    )

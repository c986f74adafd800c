"""The dimension of a campaign (2: disks, 3: spheres) as the analyses, figures and report need it.

Run files carry the attribute ``dimension`` (2D files written before scenes had a dimension do not: they
are 2D). The ensemble has it as the realization coordinate ``dimension`` (:mod:`study.ensemble`), so
``ds.sel(dimension=3)`` takes the spheres of a campaign that mixes them with disks; an analysis of
such a mix as a whole is refused, naming the runs of each dimension (its cases would mix laws).
"""

from __future__ import annotations

import numpy as np

#: Words of the report that follow the dimension.
PARTICLE_WORD = {2: "disk", 3: "sphere"}


def _runs_by_dimension(ds, values: np.ndarray, dims: list[int]) -> str:
    """The run ids of each dimension of *dims* (the sorted distinct *values*), for the error message
    (at most 5 per dimension shown)."""
    coords = getattr(ds, "coords", {})
    ids = np.asarray(ds["run_id"].values).ravel() if "run_id" in coords else None
    parts = []
    for dim in dims:
        mask = values == dim
        if ids is None:
            parts.append(f"{int(mask.sum())} run(s) of dimension {dim}")
            continue
        shown = [str(i) for i in ids[mask]]
        more = f", ... ({len(shown)} runs)" if len(shown) > 5 else ""
        parts.append(f"dimension {dim}: {', '.join(shown[:5])}{more}")
    return "; ".join(parts)


def campaign_dimension(ds) -> int:
    """2 or 3: the ``dimension`` of every run of the ensemble ``ds``: its realization coordinate
    ``dimension`` (:func:`study.ensemble.open_ensemble`), else a shared attribute (a run file, an
    ``ensemble.nc`` of an earlier version), else 2 (files written before scenes had a dimension).

    ValueError for another value, and for a mix of dimensions, naming the runs of each (select one,
    ``ds.sel(dimension=3)``, or analyse them as separate campaigns)."""
    if "dimension" in getattr(ds, "coords", {}) or "dimension" in getattr(ds, "data_vars", {}):
        values = np.asarray(ds["dimension"].values).ravel().astype(np.int64)
    elif "dimension" in ds.attrs:
        values = np.atleast_1d(np.asarray(ds.attrs["dimension"])).ravel().astype(np.int64)
    else:
        values = np.array([2])
    dims = sorted({int(v) for v in values})
    if len(dims) > 1:
        raise ValueError(
            f"the ensemble mixes runs of dimension {dims} ({_runs_by_dimension(ds, values, dims)}): an "
            "analysis needs runs of one dimension; select one (ds.sel(dimension=3)) or analyse the 2D and "
            "the 3D runs as separate campaigns"
        )
    if not dims or dims[0] not in (2, 3):
        raise ValueError(f"the ensemble's runs have dimension {dims}: expected 2 (disks) or 3 (spheres)")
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

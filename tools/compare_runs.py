"""Compare two campaign directories run file by run file, bit for bit.

    python tools/compare_runs.py DIR_A DIR_B [--ignore-attr NAME ...] [--data-only] [--by-label]

Every run file of ``DIR_A/runs`` must exist in ``DIR_B/runs`` (same run id) and the reverse. For each
pair, every variable (dimensions, dtype, values bit for bit, including NaN patterns and fill values) and
every variable and global attribute must agree, except the attributes that record when, where and how
fast a run ran (wall-clock times, host, rank, rates, provenance of the code). Exit 0 when everything
agrees, 1 with a list of differences otherwise.

Data that moved between a global attribute and a variable (the per-particle ``diameters`` / ``masses``
of a polydisperse scene: global attributes in files of earlier versions, variables on ``particle``
now) count as the same data when the values agree bit for bit.

``--data-only`` compares the data and leaves out the metadata of the variables: their attributes, and
a CF bounds variable that one file has and the other lacks (the bin edges of a coordinate both files
have, named by its ``bounds`` attribute). Values, dimensions, dtypes and global attributes stay
strict. Use it to check a change of the files' metadata (CF conventions) that must not touch data.

``--by-label`` pairs the run files by their label in each campaign's catalogue (``grid[3]``,
``DIR/catalogue.sqlite``) instead of by run id: for two campaigns whose specs differ in a setting
that enters the run id (a probe's binning, say) but not the runs' trajectories. The run id itself
and the settings that differ then show as differing global attributes.

This is how a change that is not meant to change physics is checked: run ``jobs/demo.toml`` before and
after, and compare (docs/architecture.md, "Checking a change").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import netCDF4
import numpy as np

# Attributes that differ between two executions of the same run by design.
VOLATILE = {
    "history",
    "host",
    "rank",
    "start_time",
    "end_time",
    "wall_time",
    "equilibration_wall_time",
    "probe_wall_time",
    "advance_wall_time",
    "collisions_per_second",
    "cooling_collisions_per_second",
    "git_commit",
    "coolgas_version",
    "python_version",
    "numpy_version",
    "numba_version",
    "netCDF4_version",
    "h5py_version",
    "mpi4py_version",
    "scipy_version",
    "xarray_version",
    "llvmlite_version",
    "mpi_library_version",
    "netcdf_library_version",
    "hdf5_library_version",
    "platform",
}
#: Data stored as a global attribute by earlier versions and as a variable now (study.io.PARTICLE_ARRAYS).
MOVED_TO_VARIABLES = ("diameters", "masses")


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind in "fc":
        return a.tobytes() == b.tobytes()
    return bool(np.array_equal(a, b))


def _bounds_of_shared_coordinates(da, db) -> set[str]:
    """Bounds variables named by a coordinate that both files have (CF ``bounds`` attribute)."""
    out = set()
    for ds, other in ((da, db), (db, da)):
        for name, v in ds.variables.items():
            bounds = getattr(v, "bounds", None)
            if bounds and name in other.variables:
                out.add(str(bounds))
    return out


def compare_files(pa: Path, pb: Path, ignore: set[str], data_only: bool = False) -> list[str]:
    diffs: list[str] = []
    with netCDF4.Dataset(pa) as da, netCDF4.Dataset(pb) as db:
        for ds in (da, db):
            ds.set_auto_mask(False)
        ga = {k: da.getncattr(k) for k in da.ncattrs() if k not in ignore}
        gb = {k: db.getncattr(k) for k in db.ncattrs() if k not in ignore}
        va, vb = set(da.variables), set(db.variables)
        moved = set()  # a global attribute on one side, a variable with the same values on the other
        for k in MOVED_TO_VARIABLES:
            for g, other, side in ((ga, db, vb), (gb, da, va)):
                if k in g and k not in (gb if g is ga else ga) and k in side:
                    if _same(np.asarray(g[k], dtype=np.float64), other.variables[k][...]):
                        moved.add(k)
                    else:
                        diffs.append(
                            f"{k!r}: a global attribute on one side, a variable on the other, values differ"
                        )
                        moved.add(k)
        for k in sorted((set(ga) | set(gb)) - moved):
            if k not in ga or k not in gb:
                diffs.append(f"global attribute {k!r} only in {'A' if k in ga else 'B'}")
            elif not _same(ga[k], gb[k]):
                diffs.append(f"global attribute {k!r}: {ga[k]!r} != {gb[k]!r}")
        skip = _bounds_of_shared_coordinates(da, db) if data_only else set()
        for k in sorted((va ^ vb) - moved - skip):
            diffs.append(f"variable {k!r} only in {'A' if k in va else 'B'}")
        for k in sorted(va & vb):
            x, y = da.variables[k], db.variables[k]
            if x.dimensions != y.dimensions:
                diffs.append(f"variable {k!r}: dimensions {x.dimensions} != {y.dimensions}")
                continue
            if not _same(x[...], y[...]):
                diffs.append(f"variable {k!r}: values differ")
            if data_only:
                continue
            xa = {a: x.getncattr(a) for a in x.ncattrs()}
            ya = {a: y.getncattr(a) for a in y.ncattrs()}
            for a in sorted(set(xa) | set(ya)):
                if a not in xa or a not in ya or not _same(xa[a], ya[a]):
                    diffs.append(f"variable {k!r} attribute {a!r}: {xa.get(a)!r} != {ya.get(a)!r}")
    return diffs


def _files_by_label(d: Path) -> dict[str, Path]:
    """``label -> runs/<run_id>.nc`` for the run files of campaign directory *d* its catalogue names."""
    from study.catalogue import Catalogue, CatalogueError

    try:
        with Catalogue(d / "catalogue.sqlite", readonly=True) as cat:
            rows = [(r.label, r.run_id) for r in cat.rows()]
    except (FileNotFoundError, CatalogueError) as exc:
        raise SystemExit(f"compare_runs: --by-label: {exc}") from None
    return {label: d / "runs" / f"{rid}.nc" for label, rid in rows if (d / "runs" / f"{rid}.nc").is_file()}


def compare_dirs(
    a: Path, b: Path, ignore: set[str], data_only: bool = False, by_label: bool = False
) -> tuple[int, list[str]]:
    if by_label:
        fa, fb = _files_by_label(a), _files_by_label(b)
    else:
        fa = {p.name: p for p in (a / "runs").glob("*.nc")}
        fb = {p.name: p for p in (b / "runs").glob("*.nc")}
    out = [f"{n}: only in {a}" for n in sorted(set(fa) - set(fb))]
    out += [f"{n}: only in {b}" for n in sorted(set(fb) - set(fa))]
    for n in sorted(set(fa) & set(fb)):
        out += [f"{n}: {d}" for d in compare_files(fa[n], fb[n], ignore, data_only)]
    return len(set(fa) & set(fb)), out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--ignore-attr", action="append", default=[], help="also ignore this attribute")
    p.add_argument(
        "--data-only",
        action="store_true",
        help="leave out variable attributes and CF bounds variables present on one side only",
    )
    p.add_argument(
        "--by-label",
        action="store_true",
        help="pair the run files by their label in each catalogue, not by run id",
    )
    args = p.parse_args(argv)
    n, diffs = compare_dirs(args.a, args.b, VOLATILE | set(args.ignore_attr), args.data_only, args.by_label)
    for d in diffs:
        print(d)
    what = "data " if args.data_only else ""
    print(f"compared {n} run files: {what}{'identical' if not diffs else f'{len(diffs)} differences'}")
    return 0 if n and not diffs else 1


if __name__ == "__main__":
    sys.exit(main())

"""Per-run netCDF4 files: writing (atomic), reading back, CF attributes and provenance.

Layout (docs/data-format.md): dimension ``tau`` with coordinate variable
``tau``; ``t``, ``collisions`` and ``collision_rate`` always; probe variables (``energy``, ``g`` on
``separation``, ...) as the probes declare them; a polydisperse scene's per-particle ``diameters`` /
``masses`` as variables on ``particle`` (:data:`PARTICLE_ARRAYS`; files of earlier versions have them
as global attributes, which :func:`particle_array` also reads). Global attributes: every scalar Scene
field under its own name, ``run_id``, ``t_E0``, the campaign settings, and provenance (package
version, git commit, library versions, host, rank, wall time, collisions per second).

Conventions: CF-1.8 (:func:`cf_variables`): valid UDUNITS units, a bounds variable (CF Sec. 7.1) has
neither ``units`` nor ``_FillValue`` (it shares its coordinate's), ``history`` is one line per program
that wrote the file (:func:`append_history`).

A file is written atomically (:func:`solver.atomic.atomic_path`: a temporary name unique per host
and process, fsync, rename to ``<id>.nc``), so a file with the final name is always complete
(attribute ``complete = 1``); two processes that ever wrote the same run could not interleave their
bytes. The summary attributes are those of :class:`study.record.RunRecord`.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import os
import platform
import socket
import subprocess
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from solver.atomic import atomic_path
from study import layout
from study.record import RunRecord

CONVENTIONS = layout.CONVENTIONS
#: Global attribute that marks a finished run file (set to 1 just before the rename).
COMPLETE_ATTR = "complete"
#: Attributes read back by :func:`read_run_summary` (catalogue rows, reindex): a run's record.
SUMMARY_ATTRS = RunRecord.file_attr_names()

Variable = tuple  # (dims tuple, numpy array, attrs dict)


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """Commit of the source tree the package runs from ('+dirty' if modified; 'unknown' if none)."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return "unknown"
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


_MPI_VERSION_SCRIPT = (
    "import mpi4py\n"
    "mpi4py.rc.initialize = mpi4py.rc.finalize = False\n"
    "from mpi4py import MPI\n"
    "print(MPI.Get_library_version().strip())\n"
)


def _mpi_library_version() -> str:
    """``MPI.Get_library_version()`` without initialising MPI in this process.

    If mpi4py.MPI is already loaded (an MPI rank), it is asked directly (MPI allows this call before
    MPI_Init and after MPI_Finalize). Otherwise a short subprocess imports mpi4py.MPI with
    ``mpi4py.rc.initialize = False`` and without the launcher's variables (PMI_*, ...), so neither it
    nor this process calls MPI_Init. 'not installed' without mpi4py, 'unknown' if the query fails.
    """
    import sys

    mod = sys.modules.get("mpi4py.MPI")
    if mod is not None:
        try:
            return str(mod.Get_library_version()).strip()
        except Exception:  # noqa: BLE001 - provenance must never stop a run
            return "unknown"
    if _version("mpi4py") == "not installed":
        return "not installed"
    prefixes = ("PMI_", "PMIX_", "OMPI_", "HYDRA_", "MPI_LOCAL", "I_MPI_HYDRA")
    env = {k: v for k, v in os.environ.items() if not k.startswith(prefixes)}
    try:
        out = subprocess.run(
            [sys.executable, "-c", _MPI_VERSION_SCRIPT],
            capture_output=True,
            text=True,
            timeout=60,
            env=env,
            stdin=subprocess.DEVNULL,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


@functools.lru_cache(maxsize=1)
def provenance() -> dict[str, str]:
    """Software provenance of this process: package, git commit, every library that affects results
    (numerics, file formats, MPI), platform. Stored in every run file; ``study --version`` and the
    HTML report print it. ``mpi_library_version`` is the MPI library's own version string
    (``MPI_Get_library_version``), found without initialising MPI here."""
    return {
        "coolgas_version": _version("coolgas"),
        "git_commit": git_commit(),
        "python_version": platform.python_version(),
        "numpy_version": _version("numpy"),
        "numba_version": _version("numba"),
        "llvmlite_version": _version("llvmlite"),
        "scipy_version": _version("scipy"),
        "xarray_version": _version("xarray"),
        "netCDF4_version": _version("netCDF4"),
        "h5py_version": _version("h5py"),
        "mpi4py_version": _version("mpi4py"),
        "mpi_library_version": _mpi_library_version(),
        **_library_versions(),
        "platform": platform.platform(),
    }


def _library_versions() -> dict[str, str]:
    """The C libraries under the netCDF4 module (they write every file): netCDF-C and its HDF5."""
    try:
        import netCDF4

        return {
            "netcdf_library_version": str(netCDF4.__netcdf4libversion__),
            "hdf5_library_version": str(netCDF4.__hdf5libversion__),
        }
    except Exception:  # noqa: BLE001 - provenance must never stop a run
        return {"netcdf_library_version": "unknown", "hdf5_library_version": "unknown"}


#: Per-particle arrays of a polydisperse scene: stored as variables on ``particle`` (N), not as
#: global attributes (CF: data belong in variables). name -> variable attributes.
PARTICLE_ARRAYS: dict[str, dict[str, str]] = {
    "diameters": {"units": "m", "long_name": "diameter of each disk (polydisperse scene)"},
    "masses": {"units": "kg", "long_name": "mass of each disk (polydisperse scene)"},
}


def particle_array(run: Any, name: str) -> np.ndarray | None:
    """The per-particle array ``name`` (``diameters`` or ``masses``) of a run file opened with xarray
    or netCDF4, or None for a monodisperse scene: the variable of this version's files, or the global
    attribute of files written before it."""
    if name not in PARTICLE_ARRAYS:
        raise ValueError(f"{name!r} is not a per-particle array; known: {', '.join(PARTICLE_ARRAYS)}")
    variables = getattr(run, "variables", {})
    if name in variables:
        v = variables[name]
        return np.asarray(v.values if hasattr(v, "values") else v[...], dtype=np.float64)
    attrs = getattr(run, "attrs", None)
    if attrs is None and hasattr(run, "ncattrs"):
        attrs = {k: run.getncattr(k) for k in run.ncattrs()}
    if attrs and name in attrs:
        return np.asarray(attrs[name], dtype=np.float64)
    return None


def utc_time(unix: float | None = None) -> str:
    """A unix time (default: now) as the UTC time of a ``history`` line, ``2026-01-31T12:00:00Z``."""
    when = (
        _dt.datetime.now(_dt.timezone.utc)
        if unix is None
        else _dt.datetime.fromtimestamp(unix, _dt.timezone.utc)
    )
    return when.strftime("%Y-%m-%dT%H:%M:%SZ")


def history_line(text: str) -> str:
    """One ``history`` line: ``<UTC time>: <text>`` (CF Sec. 2.6.2)."""
    return f"{utc_time()}: {text}"


def append_history(previous: str | None, text: str) -> str:
    """``history`` with the line for ``text`` appended to the earlier lines ``previous`` (CF Sec.
    2.6.2: each program that modifies a file adds a line; earlier lines are kept)."""
    lines = [ln for ln in str(previous or "").splitlines() if ln.strip()]
    return "\n".join([*lines, history_line(text)])


def file_history(path: str | Path) -> str:
    """The ``history`` of an existing netCDF file ('' if there is none or it cannot be read)."""
    path = Path(path)
    if not path.exists():
        return ""
    import netCDF4

    try:
        with netCDF4.Dataset(path) as ds:
            return str(getattr(ds, "history", ""))
    except (OSError, RuntimeError):
        return ""


def bounds_names(*groups: Mapping[str, Any]) -> set[str]:
    """Names of the bounds variables (CF Sec. 7.1) named by the ``bounds`` attribute of any variable
    in ``groups`` (mappings name -> (..., attrs) as :func:`write_run` takes, or xarray variables)."""
    out = set()
    for group in groups:
        for item in group.values():
            attrs = getattr(item, "attrs", None)
            if attrs is None:
                attrs = item[-1]
            if attrs.get("bounds"):
                out.add(str(attrs["bounds"]))
    return out


def cf_variables(coords: Mapping, variables: Mapping, attrs: Mapping) -> tuple[dict, dict, dict]:
    """The run file's layout under CF-1.8: ``(coords, variables, attrs)`` with the per-particle arrays
    (:data:`PARTICLE_ARRAYS`) moved from ``attrs`` to variables on ``particle``, and the bounds
    variables without ``units`` (CF Sec. 7.1: a boundary variable takes its coordinate's)."""
    variables = dict(variables)
    attrs = dict(attrs)
    for name, var_attrs in PARTICLE_ARRAYS.items():
        value = attrs.pop(name, None)
        if value is not None:
            variables[name] = (("particle",), np.asarray(value, dtype=np.float64), dict(var_attrs))
    for name in bounds_names(coords, variables):
        if name in variables:
            dims, arr, a = variables[name]
            variables[name] = (dims, arr, {k: v for k, v in a.items() if k != "units"})
    return dict(coords), variables, attrs


def _attr_value(v: Any) -> Any:
    """A netCDF-storable attribute value (no None, no bool, no nested containers)."""
    if isinstance(v, (bool, np.bool_)):
        return np.int8(v)
    if isinstance(v, (list, tuple)):
        return np.asarray(v)
    if isinstance(v, Mapping):
        return json.dumps(v, sort_keys=True)
    return v


def _fill_for(dtype: np.dtype):
    if dtype.kind == "f":
        return np.nan
    if dtype.kind == "i":
        return np.array(-1, dtype=dtype)
    return None


def write_run(
    path: str | Path,
    *,
    coords: Mapping[str, tuple[np.ndarray, Mapping[str, Any]]],
    variables: Mapping[str, Variable],
    attrs: Mapping[str, Any],
) -> Path:
    """Write one run's netCDF4 file atomically and return its final path.

    Parameters
    ----------
    path : path
        Final name, ``runs/<run_id>.nc``.
    coords : dict
        ``{name: (1-D array, attrs)}``: coordinate variables (one dimension each), e.g. ``tau``.
    variables : dict
        ``{name: (dims, array, attrs)}``; dimensions without a coordinate take their size from
        the array.
    attrs : dict
        Global attributes; ``None`` values are left out (netCDF has no null attribute).
    """
    path = Path(path)
    coords, variables, attrs = cf_variables(coords, variables, attrs)
    sizes: dict[str, int] = {name: len(np.asarray(a)) for name, (a, _) in coords.items()}
    for name, (dims, arr, _) in variables.items():
        arr = np.asarray(arr)
        if arr.ndim != len(dims):
            raise ValueError(f"variable {name!r}: {arr.ndim}-d array for dims {dims}")
        for d, n in zip(dims, arr.shape):
            if sizes.setdefault(d, n) != n:
                raise ValueError(f"variable {name!r}: dimension {d!r} has size {sizes[d]}, array has {n}")
    with atomic_path(path) as tmp:
        _write_dataset(tmp, sizes, coords, variables, attrs)
    return path


def _write_dataset(tmp: Path, sizes: dict, coords: Mapping, variables: Mapping, attrs: Mapping) -> None:
    import netCDF4

    ds = netCDF4.Dataset(tmp, "w", format="NETCDF4")
    try:
        for d, n in sizes.items():
            ds.createDimension(d, n)
        for name, (arr, a) in coords.items():
            arr = np.asarray(arr)
            v = ds.createVariable(name, arr.dtype, (name,))
            v[:] = arr
            v.setncatts({k: _attr_value(x) for k, x in a.items() if x is not None})
        bounds = bounds_names(coords, variables)
        for name, (dims, arr, a) in variables.items():
            arr = np.asarray(arr)
            if arr.dtype == bool:
                arr = arr.astype(np.int8)
            big = arr.size > 4096
            v = ds.createVariable(
                name,
                arr.dtype,
                dims,
                # a bounds variable has no missing values and no _FillValue (CF Sec. 7.1)
                fill_value=False if name in bounds else _fill_for(arr.dtype),
                compression="zlib" if big else None,
                shuffle=big,
            )
            v.set_auto_mask(False)
            v[...] = arr
            v.setncatts({k: _attr_value(x) for k, x in a.items() if x is not None})
        glob = {
            "Conventions": CONVENTIONS,
            "title": "coolgas run: freely cooling granular gas, event-driven simulation",
            "source": f"coolgas {provenance()['coolgas_version']} (event-driven hard disks)",
            "references": "S. Luding, C. R. Physique 3 (2002) 153-161",
            "history": history_line(f"written by coolgas `study run` on {socket.gethostname()}"),
        }
        glob.update(provenance())
        glob.update({k: v for k, v in attrs.items() if v is not None})
        glob[COMPLETE_ATTR] = np.int8(1)
        ds.setncatts({k: _attr_value(v) for k, v in glob.items()})
    finally:
        ds.close()


def is_complete(obj: Any) -> bool:
    """True if *obj* is a finished run: a path to a readable file with ``complete = 1``, or an
    already opened ``xarray.Dataset`` / ``netCDF4.Dataset`` carrying that attribute."""
    if isinstance(obj, (str, os.PathLike)):
        return read_run_summary(obj) is not None
    attrs = getattr(obj, "attrs", None)
    if attrs is None and hasattr(obj, "ncattrs"):
        attrs = {k: obj.getncattr(k) for k in obj.ncattrs()}
    try:
        return int(np.asarray((attrs or {}).get(COMPLETE_ATTR, 0)).ravel()[0]) == 1
    except (TypeError, ValueError, IndexError):
        return False


def read_run_summary(path: str | Path) -> dict | None:
    """Summary attributes of a complete run file (see :data:`SUMMARY_ATTRS`), or None if the file
    is missing, unreadable or not marked complete."""
    import netCDF4

    try:
        with netCDF4.Dataset(path) as ds:
            if int(getattr(ds, COMPLETE_ATTR, 0)) != 1:
                return None
            out = {}
            for k in SUMMARY_ATTRS:
                if k in ds.ncattrs():
                    v = ds.getncattr(k)
                    out[k] = v.item() if isinstance(v, np.generic) else v
            return out
    except (OSError, RuntimeError, ValueError):
        return None


def read_run_record(path: str | Path, directory: str | Path) -> RunRecord | None:
    """The :class:`~study.record.RunRecord` of a complete run file of the campaign in ``directory``
    (None if the file is missing, unreadable or not marked complete)."""
    summary = read_run_summary(path)
    if summary is None:
        return None
    return RunRecord.from_file_attrs(summary, path=layout.relative(directory, path))


def read_run(path: str | Path) -> dict:
    """Read a run file back: ``{"attrs": {...}, "variables": {name: array}, "dims": {name: dims}}``.

    Arrays are returned unmasked (missing samples are NaN in floats, -1 in integers).
    """
    import netCDF4

    with netCDF4.Dataset(path) as ds:
        ds.set_auto_mask(False)
        attrs = {k: ds.getncattr(k) for k in ds.ncattrs()}
        variables = {k: v[...].copy() for k, v in ds.variables.items()}
        var_attrs = {k: {a: v.getncattr(a) for a in v.ncattrs()} for k, v in ds.variables.items()}
        dims = {k: v.dimensions for k, v in ds.variables.items()}
    return {"attrs": attrs, "variables": variables, "var_attrs": var_attrs, "dims": dims}


def scene_attrs(scene: Any) -> dict[str, Any]:
    """Every Scene field as a global attribute; ``diameters`` / ``masses`` only when given (
    :func:`write_run` stores them as variables on ``particle``), and the flag ``polydisperse`` (1 if
    either is given) so readers need not test for them."""
    d = scene.to_dict()
    out = {k: v for k, v in d.items() if v is not None}
    for k in ("diameters", "masses"):
        if k in out:
            out[k] = np.asarray(out[k], dtype=np.float64)
    out["polydisperse"] = np.int8(d.get("diameters") is not None or d.get("masses") is not None)
    return out


def host_name() -> str:
    return socket.gethostname()

"""docs/data-format.md against the files a real campaign writes (run files, ensemble.nc, analysis.nc).

A small campaign with every probe (N = 200, two restitutions, two values of tc so that a further case
dimension appears, two seeds, both [stop] budgets) is run, merged and analysed with the `study`
command line; a second one-run campaign has a polydisperse scene and only the energy probe. The tables
of docs/data-format.md are parsed and compared with the files in both directions:

* every dimension, variable and global attribute in a file is documented, with the same dimensions,
  type (run files), units and variable attributes (run files);
* every documented one is in the files: rows ``always`` in every file, rows ``probe <name>`` in every
  file of a campaign with that probe (and, in run files, in no other), conditional rows of run files in
  at least one of the files written here;
* ensemble.nc keeps exactly the run-file attributes on which all merged runs agree.

A probe or writer that adds a variable or attribute without documenting it makes this test fail.

A third campaign of spheres (``dimension = 3``, every probe) checks the 3D forms: a 3D run file is
compared with the run tables overlaid by the ``-3d`` tables of the section on spheres (a row there
replaces the row of the same name; a row ``absent`` removes it), and every row of the ``-3d`` tables
must occur in its 3D files.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from solver.probes import PROBE_NAMES
from study import cli

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "data-format.md"
#: Every probe the solver has: a new probe's variables are checked as soon as it exists.
ALL_PROBES = tuple(PROBE_NAMES)
NONE = "—"

MAIN_SPEC_TEMPLATE = """
[campaign]
name = "dataformat"
[scene]
n_particles = 200
packing_fraction = 0.25
equilibrate = 5
[grid]
restitution = [0.9, 0.6]
tc = [1e-5, 2e-5]
seed = { start = 0, count = 2 }
[sampling]
tau_min = 0.1
tau_max = 30.0
samples = 8
[probes]
names = [{names}]
[probes.collision_counts]
count_max = 40
[probes.snapshot]
taus = [1.0, 10.0]
[stop]
wall_time = 600.0
collisions = 1e9
[checkpoint]
interval = 0.0
"""
MAIN_SPEC = MAIN_SPEC_TEMPLATE.replace("{names}", ", ".join(f'"{p}"' for p in ALL_PROBES))


SPHERES_SPEC = """
[campaign]
name = "spheres"
[scene]
dimension = 3
n_particles = 500
packing_fraction = 0.25
equilibrate = 5
restitution = 0.8
[sampling]
tau_min = 0.1
tau_max = 10.0
samples = 5
[probes]
names = [{names}]
[probes.snapshot]
taus = [1.0, 10.0]
[probes.order]
taus = [1.0]
""".replace("{names}", ", ".join(f'"{p}"' for p in ALL_PROBES))


def _poly_spec() -> str:
    i = np.arange(200)
    d = ", ".join(f"{x:g}" for x in np.where(i % 2 == 0, 1e-3, 1.4e-3))
    m = ", ".join(f"{x:g}" for x in np.where(i % 2 == 0, 1.0, 2.0))
    return f"""
[campaign]
name = "poly"
[scene]
n_particles = 200
packing_fraction = 0.25
restitution = 0.8
equilibrate = 5
diameters = [{d}]
masses = [{m}]
[sampling]
tau_min = 0.1
tau_max = 3.0
samples = 3
[probes]
names = ["energy"]
"""


# ---- the documented tables ----------------------------------------------------------------------
def _cells(line: str) -> list[str]:
    parts = re.split(r"(?<!\\)\|", line.strip())[1:-1]
    return [p.strip() for p in parts]


def doc_table(name: str, text: str | None = None) -> list[dict[str, str]]:
    """Rows of the table after ``<!-- table:name -->`` as dicts keyed by the header's first word."""
    text = DOC.read_text() if text is None else text
    marker = f"<!-- table:{name} -->"
    assert text.count(marker) == 1, f"{DOC.name}: marker {marker} must appear exactly once"
    lines = text.split(marker, 1)[1].lstrip("\n").splitlines()
    table = []
    for line in lines:
        if not line.startswith("|"):
            break
        table.append(line)
    header = [h.split()[0] for h in _cells(table[0])]
    rows = []
    for line in table[2:]:
        cells = _cells(line)
        assert len(cells) == len(header), f"{DOC.name} table {name}: malformed row {line!r}"
        rows.append(dict(zip(header, cells)))
    assert rows, f"{DOC.name} table {name} is empty"
    return rows


def _name(cell: str) -> str:
    m = re.fullmatch(r"`([^`]+)`", cell)
    assert m, f"{DOC.name}: a name must be in backticks, got {cell!r}"
    return m.group(1)


def _dims(cell: str) -> tuple[str, ...]:
    if cell == NONE:
        return ()
    return tuple(_name(c.strip()) for c in cell.split(","))


def documented(name: str) -> dict[str, dict[str, str]]:
    """``{name: row}`` of a table; duplicate names are an error."""
    out: dict[str, dict[str, str]] = {}
    for row in doc_table(name):
        key = _name(row[next(iter(row))])
        assert key not in out, f"{DOC.name} table {name}: {key!r} documented twice"
        out[key] = row
    return out


def documented_run(kind: str, dimension: int) -> dict[str, dict[str, str]]:
    """The run table ``kind`` for a run file of ``dimension``: in 3D overlaid by the ``-3d`` table."""
    doc = documented(f"run-{kind}")
    if dimension == 3:
        for n, row in documented(f"run-{kind}-3d").items():
            if row["present"] == "absent":
                assert n in doc, f"{DOC.name} table run-{kind}-3d: {n!r} is absent, but not a 2D row"
                doc.pop(n)
            else:
                doc[n] = row
    return doc


def required(row: dict[str, str], probes: set[str]) -> bool | None:
    """True: must be present; False: must be absent (a probe not asked for); None: optional."""
    when = row["present"]
    if when == "always":
        return True
    m = re.fullmatch(r"probe (\w+)", when)
    if m:
        assert m.group(1) in ALL_PROBES, f"{DOC.name}: unknown probe in {when!r}"
        return m.group(1) in probes
    return None


def _type(value) -> str:
    if isinstance(value, str):
        return "str"
    if isinstance(value, np.ndarray):
        return f"{value.dtype.name}[]"
    return np.asarray(value).dtype.name


# ---- the files ----------------------------------------------------------------------------------
def _open(path: Path):
    import netCDF4

    ds = netCDF4.Dataset(path)
    ds.set_auto_mask(False)
    return ds


def _units(var) -> str:
    return str(var.getncattr("units")) if "units" in var.ncattrs() else NONE


def _probes_of(ds) -> set[str]:
    return set(str(ds.getncattr("probes")).split())


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory):
    base = tmp_path_factory.mktemp("data-format")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COOLGAS_MPI", "0")
        out = {}
        for name, spec in (("main", MAIN_SPEC), ("poly", _poly_spec()), ("spheres", SPHERES_SPEC)):
            path = base / f"{name}.toml"
            path.write_text(spec)
            out[name] = base / name
            assert cli.main(["run", str(path), "--out", str(out[name]), "--in-process", "--no-progress"]) == 0
        assert cli.main(["merge", str(out["main"])]) == 0
        assert cli.main(["analyze", str(out["main"])]) == 0
        assert cli.main(["analyze", str(out["spheres"])]) == 0
    return out


def run_files(campaigns) -> list[Path]:
    files = sorted((campaigns["main"] / "runs").glob("*.nc")) + sorted(
        (campaigns["poly"] / "runs").glob("*.nc")
    )
    assert len(files) == 9
    return files


def check_run_file(path: Path, seen: set[str] | None = None) -> list[str]:
    """Differences between one run file and the run tables (names found are added to ``seen``)."""
    problems = []
    seen = set() if seen is None else seen
    with _open(path) as ds:
        dimension = int(ds.getncattr("dimension")) if "dimension" in ds.ncattrs() else 2
        dims_doc, vars_doc, attrs_doc = (
            documented_run(t, dimension) for t in ("dimensions", "variables", "attributes")
        )
        probes = _probes_of(ds)
        for kind, doc, found in (
            ("dimension", dims_doc, set(ds.dimensions)),
            ("variable", vars_doc, set(ds.variables)),
            ("global attribute", attrs_doc, set(ds.ncattrs())),
        ):
            seen |= {f"{kind}:{n}" for n in found}
            for n in sorted(found - set(doc)):
                problems.append(f"{path.name}: {kind} {n!r} is not documented in {DOC.name}")
            for n, row in doc.items():
                need = required(row, probes)
                if need is True and n not in found:
                    problems.append(f"{path.name}: documented {kind} {n!r} ({row['present']}) is missing")
                if need is False and n in found:
                    problems.append(f"{path.name}: {kind} {n!r} is present without {row['present']}")
        for n, v in ds.variables.items():
            row = vars_doc.get(n)
            if row is None:
                continue
            want = {
                "dims": _dims(row["dims"]),
                "type": row["type"],
                "units": row["units"],
                "attributes": set()
                if row["attributes"] == NONE
                else {a.strip() for a in row["attributes"].split(",")},
            }
            got = {
                "dims": tuple(v.dimensions),
                "type": v.dtype.name if hasattr(v.dtype, "name") else "str",
                "units": _units(v),
                "attributes": set(v.ncattrs()) - {"units", "_FillValue"},
            }
            for key in want:
                if want[key] != got[key]:
                    problems.append(
                        f"{path.name}: variable {n!r}: {key} {got[key]} in the file, "
                        f"{want[key]} in {DOC.name}"
                    )
        for n in ds.ncattrs():
            row = attrs_doc.get(n)
            if row is not None and _type(ds.getncattr(n)) != row["type"]:
                problems.append(
                    f"{path.name}: global attribute {n!r}: type {_type(ds.getncattr(n))} in the file, "
                    f"{row['type']} in {DOC.name}"
                )
    return problems


def test_documented_tables_are_well_formed():
    for table in (
        "run-dimensions",
        "run-variables",
        "run-attributes",
        "ensemble-dimensions",
        "ensemble-variables",
        "ensemble-attributes",
        "analysis-dimensions",
        "analysis-variables",
        "analysis-attributes",
        "run-dimensions-3d",
        "run-variables-3d",
        "run-attributes-3d",
        "analysis-variables-3d",
    ):
        for name, row in documented(table).items():
            assert row["present"], f"{table}: {name} has no 'present when'"
            required(row, set(ALL_PROBES))
            if "dims" in row:
                _dims(row["dims"])


def test_run_files_match_the_documentation(campaigns):
    seen: set[str] = set()
    problems = [p for f in run_files(campaigns) for p in check_run_file(f, seen)]
    assert not problems, "\n".join(problems)
    # conditional rows (polydisperse scenes, budgets) must occur in one of the files written here
    for kind, table in (
        ("dimension", "dimensions"),
        ("variable", "variables"),
        ("global attribute", "attributes"),
    ):
        for n, row in documented(f"run-{table}").items():
            assert f"{kind}:{n}" in seen, f"documented {kind} {n!r} ({row['present']}) is in no run file"


def test_3d_run_files_match_the_documentation(campaigns):
    files = sorted((campaigns["spheres"] / "runs").glob("*.nc"))
    assert len(files) == 1
    seen: set[str] = set()
    problems = [p for f in files for p in check_run_file(f, seen)]
    assert not problems, "\n".join(problems)
    for kind, table in (
        ("dimension", "dimensions"),
        ("variable", "variables"),
        ("global attribute", "attributes"),
    ):
        for n, row in documented(f"run-{table}-3d").items():
            if row["present"] != "absent":
                assert f"{kind}:{n}" in seen, (
                    f"documented 3D {kind} {n!r} ({row['present']}) is in no 3D file"
                )


def test_an_undocumented_variable_is_caught(campaigns, tmp_path):
    import netCDF4

    src = sorted((campaigns["main"] / "runs").glob("*.nc"))[0]
    assert check_run_file(src) == []
    bad = tmp_path / src.name
    shutil.copy(src, bad)
    with netCDF4.Dataset(bad, "a") as ds:
        v = ds.createVariable("energy_squared", "f8", ("tau",))
        v.units = "1"
        ds.variables["t"].units = "ms"
        ds.setncattr("new_budget", 1.0)
    problems = "\n".join(check_run_file(bad))
    assert "variable 'energy_squared' is not documented" in problems
    assert "variable 't': units ms in the file, s in" in problems
    assert "global attribute 'new_budget' is not documented" in problems


def test_ensemble_matches_the_documentation(campaigns):
    dims_doc, vars_doc, own = (documented(f"ensemble-{t}") for t in ("dimensions", "variables", "attributes"))
    run_attrs = documented("run-attributes")
    runs = sorted((campaigns["main"] / "runs").glob("*.nc"))
    with _open(campaigns["main"] / "ensemble.nc") as ds:
        probes = set(ALL_PROBES)
        assert ds.dimensions["realization"].size == len(runs)
        for kind, doc, found in (
            ("dimension", dims_doc, set(ds.dimensions)),
            ("variable", vars_doc, set(ds.variables)),
        ):
            assert found <= set(doc), f"undocumented ensemble {kind}s: {sorted(found - set(doc))}"
            missing = [n for n, row in doc.items() if required(row, probes) and n not in found]
            assert not missing, f"documented ensemble {kind}s missing: {missing}"
        for n, v in ds.variables.items():
            assert tuple(v.dimensions) == _dims(vars_doc[n]["dims"]), n
            assert _units(v) == vars_doc[n]["units"], n
        missing = [n for n, row in own.items() if required(row, probes) and n not in ds.ncattrs()]
        assert not missing, f"documented ensemble attributes missing: {missing}"
        for n in own:
            if n in ds.ncattrs():
                assert _type(ds.getncattr(n)) == own[n]["type"], n
        # every other attribute is a run-file attribute on which all runs agree, and every such one is kept
        never = {"run_id", "seed", "complete"} | {
            n for n, row in vars_doc.items() if row["dims"] == "`realization`"
        }
        values: dict[str, list] = {}
        for path in runs:
            with _open(path) as r:
                for n in r.ncattrs():
                    values.setdefault(n, []).append(r.getncattr(n))
        agree = {
            n
            for n, vals in values.items()
            if n not in own
            and n not in never
            and all(np.array_equal(np.asarray(vals[0]), np.asarray(x)) for x in vals)
        }
        copied = set(ds.ncattrs()) - set(own)
        assert copied <= set(run_attrs), (
            f"undocumented ensemble attributes: {sorted(copied - set(run_attrs))}"
        )
        assert copied == agree, (
            f"kept but differing: {sorted(copied - agree)}; agreeing but dropped: {sorted(agree - copied)}"
        )


def test_analysis_matches_the_documentation(campaigns):
    dims_doc, vars_doc, attrs_doc = (
        documented(f"analysis-{t}") for t in ("dimensions", "variables", "attributes")
    )
    probes = set(ALL_PROBES)
    with _open(campaigns["main"] / "analysis.nc") as ds:
        case = [
            d
            for d in (
                "restitution",
                "n_particles",
                "packing_fraction",
                "tc",
                "vbar0",
                "diameter",
                "mass",
                "equilibrate",
            )
            if d in ds.dimensions
        ]
        assert case == ["restitution", "n_particles", "packing_fraction", "tc"]  # tc varies in this campaign
        for kind, doc, found in (
            ("dimension", dims_doc, set(ds.dimensions)),
            ("variable", vars_doc, set(ds.variables)),
            ("global attribute", attrs_doc, set(ds.ncattrs())),
        ):
            assert found <= set(doc), f"undocumented analysis {kind}s: {sorted(found - set(doc))}"
            missing = [n for n, row in doc.items() if required(row, probes) and n not in found]
            assert not missing, f"documented analysis {kind}s missing: {missing}"
        problems = []
        for n, v in ds.variables.items():
            doc_dims = _dims(vars_doc[n]["dims"])
            want = (*case, *doc_dims[1:]) if doc_dims[:1] == ("case",) else doc_dims
            if tuple(v.dimensions) != want:
                problems.append(f"{n}: dims {v.dimensions} in the file, {want} documented")
            if _units(v) != vars_doc[n]["units"]:
                problems.append(f"{n}: units {_units(v)} in the file, {vars_doc[n]['units']} documented")
        assert not problems, "\n".join(problems)
        # every probe ran, so every registered analysis ran, but finite_size (runs of one N here)
        from study.analysis import ANALYSES

        assert set(str(ds.getncattr("analyses")).split(", ")) == set(ANALYSES) - {"finite_size"}


def test_3d_analysis_matches_the_documentation(campaigns):
    """analysis.nc of spheres: the analysis table overlaid by analysis-variables-3d."""
    doc = documented("analysis-variables")
    for n, row in documented("analysis-variables-3d").items():
        if row["present"] == "absent":
            doc.pop(n)
        else:
            doc[n] = row
    with _open(campaigns["spheres"] / "analysis.nc") as ds:
        found = set(ds.variables) - set(ds.dimensions)
        assert found <= set(doc), f"undocumented 3D analysis variables: {sorted(found - set(doc))}"
        for n, row in documented("analysis-variables-3d").items():
            if row["present"] == "absent":
                assert n not in ds.variables, n
            else:
                assert n in ds.variables, f"documented 3D analysis variable {n!r} missing"
                assert _units(ds.variables[n]) == row["units"], n

"""The self-contained HTML report (study/html_report.py): rendering, embedding, provenance, no paths;
and report.html of a real tiny campaign opened in headless Chromium (playwright).

The browser test needs Debian's chromium (/usr/bin/chromium; scripts/install-browser.sh, which
.ci/run calls, installs it) and playwright from PyPI (the test extra); it skips, saying which is
missing, where either is not there. It saves a screenshot to /tmp/report-html.png.
"""

import base64
import os
import re
import shutil
from pathlib import Path

import pytest
from test_ensemble_synthetic import write_synthetic_campaign

from study import cli
from study import io as study_io
from study.html_report import markdown_to_html, render_html
from study.report import report_campaign

PNG = b"\x89PNG\r\n\x1a\n"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SCREENSHOT = Path("/tmp/report-html.png")
#: An absolute path in running text: a slash that starts a word, a name, and another slash.
ABSOLUTE_PATH = re.compile(r"(?:^|[\s`'\"(=\[])/[A-Za-z0-9._~-]+/")

TINY_SPEC = """
[campaign]
name = "tiny-html"
description = "tiny <&> campaign"
[scene]
n_particles = 200
equilibrate = 5
[grid]
restitution = [0.9, 0.7]
seed = { start = 0, count = 2 }
[sampling]
tau_min = 0.1
tau_max = 3.0
samples = 4
[probes]
names = ["energy", "clusters", "rdf", "collision_counts", "snapshot"]
[probes.collision_counts]
count_max = 20
[probes.snapshot]
taus = [3.0]
"""


def _linked_figures(md: str) -> list[str]:
    return re.findall(r"!\[[^]]*\]\(([^)]+\.png)\)", md)


def _data_uris(page: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)]


@pytest.fixture(scope="module")
def tiny_campaign(tmp_path_factory):
    """A real tiny campaign (4 runs, N = 200) run and reported by `study run --in-process --report`."""
    root = tmp_path_factory.mktemp("html")
    spec = root / "tiny.toml"
    spec.write_text(TINY_SPEC)
    out = root / "tiny-out"
    old = os.environ.get("COOLGAS_MPI")
    os.environ["COOLGAS_MPI"] = "0"
    try:
        code = cli.main(["run", str(spec), "--out", str(out), "--in-process", "--report", "-q"])
    finally:
        if old is None:
            os.environ.pop("COOLGAS_MPI", None)
        else:
            os.environ["COOLGAS_MPI"] = old
    assert code == 0
    return out


def test_html_embeds_every_figure_of_report_md_and_its_tables(tiny_campaign):
    md_path = tiny_campaign / "report" / "report.md"
    md = md_path.read_text()
    page = (tiny_campaign / "report" / "report.html").read_text()  # written by `study run --report`
    figures = _linked_figures(md)
    assert len(figures) >= 6  # Fig. 1 x 2, 2, 4, 5, 6 x 2
    # the embedded images are the report's PNG files, byte for byte, in report.md's order
    assert _data_uris(page) == [(md_path.parent / name).read_bytes() for name in figures]
    assert '<img src="fig' not in page and 'href="fig' not in page  # nothing links to a file
    # every Markdown table of report.md becomes a table of the page, plus the provenance table;
    # among them one comparison table and one window-map table per case (2 restitutions)
    md_tables = [b for b in re.split(r"\n\s*\n", md) if b.lstrip().startswith("|") and "\n|---" in b]
    assert page.count("<table") == len(md_tables) + 1 and page.count("<th>quantity</th>") == 2
    assert page.count("<th>start \\ end</th>") == 2
    assert "<td>-0.920 +- 0.002</td>" in page and "<td>258.05 (paper parameters)</td>" in page
    # the definitions, escaped (<M> is text, not a tag); the spec copy, escaped
    assert "&lt;M&gt;: number-average cluster size" in page and "<M>" not in page
    assert 'description = "tiny &lt;&amp;&gt; campaign"' in page
    # the captions follow their figures
    assert re.search(r'<figure id="fig2_energy">\n<img [^>]+>\n<figcaption>Fig. 2 analogue', page)
    # no absolute path: report.md and the page name the directory by its name only
    assert str(tiny_campaign) not in md and str(tiny_campaign) not in page
    assert "Campaign directory `tiny-out`" in md and "Campaign directory <code>tiny-out</code>" in page
    assert not re.search(r"<script|<link |@import|https?://(?!pypi\.org)", page)


def test_html_provenance_lists_what_the_runs_and_the_report_ran_with(tmp_path):
    write_synthetic_campaign(tmp_path, restitutions=(0.8,), seeds=(0, 1), probes=("energy",), n_particles=200)
    report_campaign(tmp_path)
    page = render_html(tmp_path)
    prov = page[page.index('<table id="provenance-table">') :]
    rows = dict(re.findall(r"<tr><th>([^<]+)</th>(.*?)</tr>", prov, flags=re.S))
    for label in ("coolgas", "git commit", "numpy", "numba", "llvmlite", "scipy", "xarray", "netCDF4"):
        assert label in rows, label
    for label in ("h5py", "mpi4py", "MPI library", "host", "date"):
        assert label in rows, label
    mine = study_io.provenance()
    # the synthetic run files were written by this process: both columns agree
    for key, label in (("numba_version", "numba"), ("scipy_version", "scipy"), ("git_commit", "git commit")):
        cells = re.findall(r'<td class="prov">(.*?)</td>', rows[label], flags=re.S)
        assert cells == [mine[key], mine[key]], label
    assert "(no <code>campaign.toml</code> in the campaign directory)" in page


def test_runs_that_recorded_different_versions_are_counted(tmp_path):
    import netCDF4

    paths = write_synthetic_campaign(
        tmp_path, restitutions=(0.8,), seeds=(0, 1, 2), probes=("energy",), n_particles=200
    )
    with netCDF4.Dataset(paths[0], "a") as ds:
        ds.setncattr("numba_version", "0.0.1-old")
    with netCDF4.Dataset(paths[1], "a") as ds:
        ds.delncattr("llvmlite_version")
    report_campaign(tmp_path)
    page = render_html(tmp_path)
    assert "0.0.1-old  [1 of 3 runs]" in page
    assert f"{study_io.provenance()['numba_version']}  [2 of 3 runs]" in page
    assert "(not recorded)  [1 of 3 runs]" in page


def test_a_missing_figure_or_report_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="run `study report` first"):
        render_html(tmp_path)
    report_dir = tmp_path / "report"
    report_dir.mkdir()
    with pytest.raises(FileNotFoundError, match="fig_gone.png: figure linked from report.md is missing"):
        markdown_to_html("# t\n\n![fig_gone.png](fig_gone.png)\n", report_dir)
    with pytest.raises(ValueError, match="not a PNG file beside the report"):
        markdown_to_html("![x](../../etc/passwd.png)\n", report_dir)
    (report_dir / "fake.png").write_bytes(b"GIF89a not a png")
    with pytest.raises(ValueError, match="fake.png: not a PNG file"):
        markdown_to_html("![x](fake.png)\n", report_dir)


def test_markdown_subset_renders_as_expected(tmp_path):
    md = (
        "# Title\n\nA `x<y` and **bold**\nline two.\n\n"
        "| a | b |\n|---|---|\n| 1 | <2> |\n\n- one\n- two\n  more\n"
    )
    body, toc = markdown_to_html(md + "\n## Second part\n", tmp_path)
    assert '<h1 id="title">Title</h1>' in body
    assert "<p>A <code>x&lt;y</code> and <strong>bold</strong> line two.</p>" in body
    assert "<thead><tr><th>a</th><th>b</th></tr></thead>" in body and "<td>&lt;2&gt;</td>" in body
    assert "<li>one</li>\n<li>two more</li>" in body
    assert toc == [("second-part", "Second part")]


def test_report_html_flag_of_the_cli(tmp_path, capsys):
    write_synthetic_campaign(tmp_path, restitutions=(0.8,), seeds=(0, 1), probes=("energy",), n_particles=200)
    assert cli.main(["report", str(tmp_path)]) == 0
    assert not (tmp_path / "report" / "report.html").exists()
    assert cli.main(["report", str(tmp_path), "--html"]) == 0
    out = capsys.readouterr().out
    assert "study: html report -> " in out
    assert _data_uris((tmp_path / "report" / "report.html").read_text())[0][:8] == PNG


# ---- the real browser ---------------------------------------------------------------------------
def _browser_or_skip():
    if not (os.path.exists(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        pytest.skip(f"no {CHROMIUM}: install Debian's chromium (scripts/install-browser.sh, run by .ci/run)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        pytest.skip(f"playwright is not installed ({exc}); it is in the test extra: pip install '.[test]'")
    return sync_playwright


def open_in_chromium(campaign: Path, screenshot: Path) -> dict:
    """Open ``campaign/report/report.html`` in headless Chromium, from a copy in a directory of its
    own (the page must not depend on files beside it), check what every report must pass, save a
    full-page screenshot; return what the page showed (images, tables, text, spec) for more checks."""
    sync_playwright = _browser_or_skip()
    md = (campaign / "report" / "report.md").read_text()
    alone = Path(str(campaign) + "-page")
    alone.mkdir(exist_ok=True)
    shutil.copy(campaign / "report" / "report.html", alone / "report.html")
    problems, requests = [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on(
                "console",
                lambda m: (
                    problems.append(f"console {m.type}: {m.text}") if m.type in ("error", "warning") else None
                ),
            )
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto((alone / "report.html").as_uri(), wait_until="load")
            shown = {
                "images": page.evaluate(
                    "Array.from(document.images).map(i => ({ok: i.complete, w: i.naturalWidth,"
                    " h: i.naturalHeight, src: i.src.slice(0, 22)}))"
                ),
                "tables": page.evaluate(
                    "Array.from(document.querySelectorAll('table')).map(t => ({rows: t.rows.length,"
                    " head: Array.from(t.rows[0].cells).map(c => c.innerText)}))"
                ),
                "text": page.inner_text("body"),
                "spec": page.inner_text("#spec"),
            }
            page.screenshot(path=str(screenshot), full_page=True)
        finally:
            browser.close()

    assert problems == []  # no console errors or warnings, no script errors, no failed loads
    assert [u for u in requests if not u.startswith(("file:", "data:"))] == []
    # every figure of report.md is there and decodes
    assert len(shown["images"]) == len(_linked_figures(md)) > 0
    for im in shown["images"]:
        assert im["ok"] and im["w"] > 0 and im["h"] > 0 and im["src"] == "data:image/png;base64,", im
    # the comparison tables (one per case, 11 rows with the header: 9, plus the local-slope plateau,
    # none on this sparse grid, and the window-map range), the window-map tables (one per case, as
    # many rows as start edges plus the header), then the provenance table
    tables = shown["tables"]
    n_cases = md.count("| quantity | ours | paper |")
    # every Markdown table of report.md (the comparison tables first), then the provenance table
    md_tables = [b for b in re.split(r"\n\s*\n", md) if b.lstrip().startswith("|") and "\n|---" in b]
    assert n_cases >= 1 and len(tables) == len(md_tables) + 1
    assert [t["head"] for t in tables[:n_cases]] == [["quantity", "ours", "paper"]] * n_cases
    assert [t["rows"] for t in tables[:n_cases]] == [
        len(b.strip().splitlines()) - 1 for b in md_tables[:n_cases]
    ]  # header + body rows (the separator line is no row)
    n_maps = md.count("| start \\ end |")
    assert n_maps == n_cases and sum(t["head"][0] == "start \\ end" for t in tables) == n_maps
    assert tables[-1]["head"] == ["item", "runs", "this report"] and tables[-1]["rows"] >= 15
    text = shown["text"]
    for needed in ("Definitions", "t_E^-1(0) = 8 nu g(nu)", "Provenance", "llvmlite", "MPI library"):
        assert needed in text, needed
    assert shown["spec"].strip() == (campaign / "campaign.toml").read_text().strip()
    # no absolute path anywhere in the page's text
    assert str(campaign.resolve()) not in text and str(campaign.resolve().parent) not in text
    assert ABSOLUTE_PATH.findall(text) == []
    assert screenshot.read_bytes()[:8] == PNG
    return shown


def test_report_html_opens_in_headless_chromium(tiny_campaign):
    shown = open_in_chromium(tiny_campaign, SCREENSHOT)
    # Fig. 1 x 2, Fig. 2, 4, 5, Fig. 6 x 2, then beyond the paper: the TC-elastic fraction and the two
    # decay-exponent figures (open_in_chromium checks every figure and table of report.md is shown)
    assert len(shown["images"]) >= 7 + 3
    heads = [t["head"][0] for t in shown["tables"]]
    assert heads.count("quantity") == 2 and heads.count("start \\ end") == 2
    # what the run files recorded: the MPI library's version string, as this process finds it
    mpi_first = study_io.provenance()["mpi_library_version"].splitlines()[0].strip()
    assert mpi_first and mpi_first != "unknown" and shown["text"].count(mpi_first) == 2
    assert shown["spec"].strip() == TINY_SPEC.strip()


@pytest.mark.skipif(
    not os.environ.get("COOLGAS_REPORT_DIR"),
    reason="COOLGAS_REPORT_DIR=DIR opens that campaign's report.html too (e.g. the demo's)",
)
def test_a_given_campaigns_report_html_opens_in_headless_chromium():
    campaign = Path(os.environ["COOLGAS_REPORT_DIR"])
    shown = open_in_chromium(campaign, Path("/tmp/report-html-given.png"))
    print(f"{campaign.name}: {len(shown['images'])} images decoded, {len(shown['tables'])} tables")


def test_provenance_has_the_netcdf_and_hdf5_libraries_the_run_files_recorded(tmp_path):
    """The runs' column shows the netCDF-C and HDF5 library versions of the run files (not of the
    process that makes the report): a value no library here has is shown, counted by runs."""
    import netCDF4

    paths = write_synthetic_campaign(
        tmp_path, restitutions=(0.8,), seeds=(0, 1, 2), probes=("energy",), n_particles=200
    )
    with netCDF4.Dataset(paths[0], "a") as ds:
        ds.setncattr("netcdf_library_version", "4.6.0-elsewhere")
        ds.setncattr("hdf5_library_version", "1.8.99-elsewhere")
    with netCDF4.Dataset(paths[1], "a") as ds:
        ds.delncattr("hdf5_library_version")  # a file written before it was recorded
    report_campaign(tmp_path)
    prov = render_html(tmp_path)
    prov = prov[prov.index('<table id="provenance-table">') :]
    rows = dict(re.findall(r"<tr><th>([^<]+)</th>(.*?)</tr>", prov, flags=re.S))
    mine = study_io.provenance()
    netcdf = re.findall(r'<td class="prov">(.*?)</td>', rows["netCDF-C library"], flags=re.S)
    hdf5 = re.findall(r'<td class="prov">(.*?)</td>', rows["HDF5 library (of netCDF4)"], flags=re.S)
    assert netcdf[0].splitlines() == [
        f"{mine['netcdf_library_version']}  [2 of 3 runs]",
        "4.6.0-elsewhere  [1 of 3 runs]",
    ]
    assert sorted(hdf5[0].splitlines()) == sorted(
        [
            f"{mine['hdf5_library_version']}  [1 of 3 runs]",
            "1.8.99-elsewhere  [1 of 3 runs]",
            "(not recorded)  [1 of 3 runs]",
        ]
    )
    # the report's own column: this process's libraries
    assert netcdf[1] == mine["netcdf_library_version"] and hdf5[1] == mine["hdf5_library_version"]
    assert mine["netcdf_library_version"] not in ("", "unknown")

"""The campaign report as one self-contained HTML page: ``DIR/report/report.html``.

``write_html_report(dir)`` renders ``DIR/report/report.md`` (written by
:func:`study.report.report_campaign`, the one source of the report's text, tables and definitions)
into HTML, embeds every figure it links as a base64 PNG, and adds the provenance:

* the report itself: date, host, and this process's coolgas version, git commit and libraries
  (:func:`study.io.provenance`: numpy, numba, llvmlite, scipy, xarray, netCDF4 with the netCDF-C
  and HDF5 libraries under it, h5py, mpi4py and the MPI library's own version string);
* the runs: what their files recorded (the same keys; every distinct value with the number of runs),
  the hosts they ran on and the dates they ran between;
* the campaign spec (``DIR/campaign.toml``, the copy ``study run`` keeps).

The page needs nothing else: no scripts, no external style sheets, no links to files. It holds no
absolute path: the campaign directory is named by its own name, and the home directory is ``~``.

``study report DIR --html`` and ``study run ... --report`` write it beside ``report.md``.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import os
import re
import socket
import struct
from collections import Counter
from pathlib import Path

from solver.atomic import atomic_write_text
from study.catalogue import SPEC_COPY
from study.report import REPORT_DIR

MARKDOWN_NAME = "report.md"
HTML_NAME = "report.html"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: Provenance keys (run-file global attributes, :func:`study.io.provenance`) in display order.
PROVENANCE_KEYS = (
    ("coolgas_version", "coolgas"),
    ("git_commit", "git commit"),
    ("python_version", "Python"),
    ("numpy_version", "numpy"),
    ("numba_version", "numba"),
    ("llvmlite_version", "llvmlite"),
    ("scipy_version", "scipy"),
    ("xarray_version", "xarray"),
    ("netCDF4_version", "netCDF4"),
    ("netcdf_library_version", "netCDF-C library"),
    ("hdf5_library_version", "HDF5 library (of netCDF4)"),
    ("h5py_version", "h5py"),
    ("mpi4py_version", "mpi4py"),
    ("mpi_library_version", "MPI library"),
    ("platform", "platform"),
)

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 0 auto;
       max-width: 70em; padding: 1em 2em 3em; line-height: 1.45; color: #1a1a1a; background: #fff; }
h1 { border-bottom: 2px solid #446; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #ccd; padding-bottom: .15em; margin-top: 2em; }
nav { background: #f4f5f8; padding: .5em 1em; border-radius: 4px; }
nav a { margin-right: 1.2em; }
table { border-collapse: collapse; margin: .5em 0 1.5em; }
th, td { border: 1px solid #bbc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #eef0f5; }
tbody th { white-space: nowrap; }
tbody tr:nth-child(even) { background: #fafafd; }
code, pre { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, monospace; font-size: .92em; }
pre { background: #f6f6f8; border: 1px solid #dde; padding: .6em .8em; overflow-x: auto; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: .95em; color: #333; max-width: 60em; }
td.prov { white-space: pre-wrap; font-family: ui-monospace, "DejaVu Sans Mono", Menlo, monospace; }
"""


# ---- paths ----------------------------------------------------------------------------------------
def _scrubber(directory: Path):
    """A function that removes absolute paths this report could leak: the campaign directory (named
    by its own name), its parents, and the home directory (``~``)."""
    pairs = []
    resolved = directory.resolve()
    for p in {resolved, directory.absolute()}:
        pairs.append((str(p), p.name or "."))
    home = os.path.expanduser("~")
    if home not in ("", "/"):
        pairs.append((home, "~"))
    pairs.sort(key=lambda kv: -len(kv[0]))  # longest first: the directory before its home parent

    def scrub(text: str) -> str:
        for old, new in pairs:
            text = text.replace(old, new)
        return text

    return scrub


def _text(s: str) -> str:
    """Escape element text (quotes stay as they are; attributes use html.escape)."""
    return html.escape(s, quote=False)


# ---- Markdown (the subset report.md uses) -> HTML ------------------------------------------------
_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)\s*$")


def _inline(text: str) -> str:
    """Escape ``text`` and render its inline Markdown: ``code`` and **bold**."""
    out = []
    for i, part in enumerate(re.split(r"`([^`]*)`", text)):
        if i % 2:
            out.append(f"<code>{_text(part)}</code>")
        else:
            esc = _text(part)
            out.append(re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", esc))
    return "".join(out)


def _cells(line: str) -> list[str]:
    s = line.strip()
    if s.startswith("|"):
        s = s[1:]
    if s.endswith("|"):
        s = s[:-1]
    return [c.strip() for c in s.split("|")]


def _png_size(data: bytes) -> tuple[int, int] | None:
    if data[:8] != PNG_MAGIC or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


def _figure(report_dir: Path, name: str, alt: str, caption: str | None) -> str:
    """A <figure> with the PNG ``report_dir/name`` embedded as a data URI."""
    if "/" in name or "\\" in name or name.startswith(".") or not name.lower().endswith(".png"):
        raise ValueError(f"{report_dir / MARKDOWN_NAME}: figure {name!r} is not a PNG file beside the report")
    path = report_dir / name
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(
            f"{path}: figure linked from {MARKDOWN_NAME} is missing (run `study report` again)"
        ) from None
    size = _png_size(data)
    if size is None:
        raise ValueError(f"{path}: not a PNG file")
    w, h = size
    uri = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
    cap = f"\n<figcaption>{_inline(caption)}</figcaption>" if caption else ""
    return (
        f'<figure id="{html.escape(Path(name).stem)}">\n'
        f'<img src="{uri}" alt="{html.escape(alt)}" width="{w}" height="{h}">{cap}\n</figure>'
    )


def markdown_to_html(text: str, report_dir: Path) -> tuple[str, list[tuple[str, str]]]:
    """Render report.md's Markdown (headings, paragraphs, ``-`` lists, pipe tables, images on their
    own line, inline code and bold) to HTML. An image's following paragraph becomes its caption.

    Returns the HTML and the list of (id, title) of the second-level headings (for the page's
    navigation). Other Markdown is shown as plain, escaped text.
    """
    blocks: list[list[str]] = []
    cur: list[str] = []
    for line in text.splitlines():
        if line.strip():
            # a heading, an image, a table or a list starts a block of its own kind
            starts = line.startswith("#") or _IMAGE.match(line)
            if cur and (starts or (line.startswith("|") != cur[-1].startswith("|"))):
                blocks.append(cur)
                cur = []
            cur.append(line)
            if starts:
                blocks.append(cur)
                cur = []
        elif cur:
            blocks.append(cur)
            cur = []
    if cur:
        blocks.append(cur)

    out: list[str] = []
    toc: list[tuple[str, str]] = []
    i = 0
    while i < len(blocks):
        b = blocks[i]
        first = b[0]
        m = re.match(r"^(#{1,6})\s+(.*)$", first)
        img = _IMAGE.match(first)
        if m:
            level, title = len(m.group(1)), m.group(2).strip()
            ident = re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-") or f"s{i}"
            if level == 2:
                toc.append((ident, title))
            out.append(f'<h{level} id="{ident}">{_inline(title)}</h{level}>')
        elif img:
            caption = None
            nxt = blocks[i + 1] if i + 1 < len(blocks) else None
            if nxt and not re.match(r"^(#|\||- |!\[)", nxt[0]):
                caption = " ".join(s.strip() for s in nxt)
                i += 1
            out.append(_figure(report_dir, img.group(2), img.group(1), caption))
        elif first.startswith("|"):
            rows = [_cells(s) for s in b]
            body = rows[1:]
            if body and all(re.fullmatch(r":?-{3,}:?", c) for c in body[0]):
                body = body[1:]
            head = "".join(f"<th>{_inline(c)}</th>" for c in rows[0])
            trs = "\n".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body)
            out.append(f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{trs}\n</tbody>\n</table>")
        elif first.startswith("- "):
            items: list[str] = []
            for s in b:
                if s.startswith("- "):
                    items.append(s[2:].strip())
                elif items:
                    items[-1] += " " + s.strip()
            out.append("<ul>\n" + "\n".join(f"<li>{_inline(x)}</li>" for x in items) + "\n</ul>")
        else:
            out.append(f"<p>{_inline(' '.join(s.strip() for s in b))}</p>")
        i += 1
    return "\n".join(out), toc


# ---- provenance -----------------------------------------------------------------------------------
def _run_provenance(directory: Path) -> dict:
    """What the complete run files recorded: per provenance key a Counter of values, the hosts
    (Counter) and the earliest start and latest end (unix time, or None)."""
    import netCDF4

    from study.io import COMPLETE_ATTR

    keys = [k for k, _ in PROVENANCE_KEYS]
    values: dict[str, Counter] = {k: Counter() for k in keys}
    hosts: Counter = Counter()
    start, end = [], []
    n = 0
    for path in sorted((directory / "runs").glob("*.nc")):
        try:
            with netCDF4.Dataset(path) as ds:
                attrs = set(ds.ncattrs())
                if COMPLETE_ATTR not in attrs or int(ds.getncattr(COMPLETE_ATTR)) != 1:
                    continue
                n += 1
                for k in keys:
                    values[k][str(ds.getncattr(k)).strip() if k in attrs else "(not recorded)"] += 1
                if "host" in attrs:
                    hosts[str(ds.getncattr("host"))] += 1
                for name, acc in (("start_time", start), ("end_time", end)):
                    if name in attrs:
                        acc.append(float(ds.getncattr(name)))
        except (OSError, RuntimeError, ValueError):
            continue
    return {
        "n": n,
        "values": values,
        "hosts": hosts,
        "start": min(start) if start else None,
        "end": max(end) if end else None,
    }


def _utc(t: float | None) -> str:
    if t is None:
        return "-"
    return _dt.datetime.fromtimestamp(t, _dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def _counted(counter: Counter, n: int) -> str:
    if not counter:
        return "(not recorded)"
    if len(counter) == 1:
        return next(iter(counter))
    return "\n".join(f"{v}  [{c} of {n} runs]" for v, c in counter.most_common())


def provenance_html(directory: Path, now: _dt.datetime) -> str:
    """The provenance section: this report's process, the runs' files, the campaign spec."""
    from study.io import provenance

    mine = provenance()
    runs = _run_provenance(directory)
    rows = []
    for key, label in PROVENANCE_KEYS:
        rows.append(
            f"<tr><th>{_text(label)}</th>"
            f'<td class="prov">{_text(_counted(runs["values"][key], runs["n"]))}</td>'
            f'<td class="prov">{_text(str(mine.get(key, "unknown")))}</td></tr>'
        )
    rows.append(
        f'<tr><th>host</th><td class="prov">{_text(_counted(runs["hosts"], runs["n"]))}</td>'
        f'<td class="prov">{_text(socket.gethostname())}</td></tr>'
    )
    rows.append(
        f'<tr><th>date</th><td class="prov">{_utc(runs["start"])} to {_utc(runs["end"])}</td>'
        f'<td class="prov">{now.strftime("%Y-%m-%d %H:%M:%S UTC")}</td></tr>'
    )
    parts = [
        '<h2 id="provenance">Provenance</h2>',
        f"<p>The software that produced the {runs['n']} complete run files (as each file records it; "
        "several values are listed with their number of runs) and the software that made this report "
        "(its analysis and figures).</p>",
        '<table id="provenance-table">',
        "<thead><tr><th>item</th><th>runs</th><th>this report</th></tr></thead>",
        "<tbody>",
        *rows,
        "</tbody>",
        "</table>",
        '<h3 id="campaign-spec">Campaign spec</h3>',
    ]
    spec = directory / SPEC_COPY
    if spec.exists():
        parts.append(
            f"<p>The copy <code>{SPEC_COPY}</code> that <code>study run</code> keeps in the campaign "
            "directory:</p>"
        )
        parts.append(f'<pre id="spec">{_text(spec.read_text(errors="replace"))}</pre>')
    else:
        parts.append(f"<p>(no <code>{SPEC_COPY}</code> in the campaign directory)</p>")
    return "\n".join(parts)


# ---- the page -------------------------------------------------------------------------------------
def render_html(directory: str | Path) -> str:
    """The HTML text of the report of campaign ``directory`` (see the module docstring)."""
    directory = Path(directory)
    report_dir = directory / REPORT_DIR
    md_path = report_dir / MARKDOWN_NAME
    if not md_path.exists():
        raise FileNotFoundError(f"{md_path}: no Markdown report to render (run `study report` first)")
    scrub = _scrubber(directory)
    now = _dt.datetime.now(_dt.timezone.utc)
    body, toc = markdown_to_html(scrub(md_path.read_text()), report_dir)
    prov = scrub(provenance_html(directory, now))
    toc.append(("provenance", "Provenance"))
    nav = " ".join(f'<a href="#{i}">{_text(t)}</a>' for i, t in toc)
    title = f"coolgas campaign report: {directory.resolve().name}"
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        '<meta name="generator" content="coolgas study.html_report">\n'
        f"<title>{_text(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<nav>{nav}</nav>\n{body}\n{prov}\n</body>\n</html>\n"
    )


def write_html_report(directory: str | Path) -> Path:
    """Write ``directory/report/report.html`` (atomically) from ``report.md`` and the campaign's
    files; return its path. Run :func:`study.report.report_campaign` first."""
    directory = Path(directory)
    text = render_html(directory)
    return atomic_write_text(directory / REPORT_DIR / HTML_NAME, text)

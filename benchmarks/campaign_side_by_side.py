"""Two commits' campaigns side by side, in the same hours, and their wall times (issue 15).

::

    python benchmarks/campaign_side_by_side.py run --tree before=/path/clone-A:/path/venv-A \\
        --tree after=/path/clone-B:/path/venv-B --out /path/side --until 06:40
    python benchmarks/campaign_side_by_side.py summary --out /path/side

A campaign's wall time before and after an engine change is only comparable when both ran under
the same load, and this machine's speed moves by 2-4x between days. So both run at once, one
``study run SPEC --ranks 1`` each (each commit's own ``SPEC``, default ``jobs/luding2002.toml``,
from its own checkout and venv), and share the load of the hours they run in. ``run`` starts both
(or resumes them: a campaign continues from its checkpoints), waits, and at ``--until`` (UTC,
HH:MM) sends SIGTERM to both at once; a campaign that does not finish in one session is resumed
by the same command in the next. Each start and exit goes into ``OUT/sessions.log``. When one
campaign is done and the other is not, the done one is started again into ``OUT/NAME.load`` (not
measured, killed at the end), so the other one finishes under the same load it began under.

``summary`` reads the sessions and both catalogues (``OUT/NAME/catalogue.sqlite``): per run, its
wall time and collisions in each campaign (the same run has the same collisions in both when the
trajectories are the same); per campaign, the summed wall time of its sessions, the collisions done
(finished runs, and checkpointed ones up to their checkpoint) and their rate. The campaign wall
time at ``--ranks 1`` is about twice that of ``--ranks 2`` on two free cores; their ratio is the
comparison. Not a test: pytest does not collect it.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path


def _log(out: Path, *fields) -> None:
    with open(out / "sessions.log", "a") as f:
        f.write(" ".join(str(x) for x in fields) + "\n")


def _deadline(until: str | None) -> float | None:
    if until is None:
        return None
    hh, mm = (int(x) for x in until.split(":"))
    now = dt.datetime.now(dt.timezone.utc)
    t = now.replace(hour=hh, minute=mm, second=0, microsecond=0)
    if t <= now:
        t += dt.timedelta(days=1)
    return t.timestamp()


def _children(pid: int, name: str) -> list[int]:
    """The child processes of *pid* whose command line contains *name* (Linux /proc)."""
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []
    out = []
    for k in kids:
        try:
            if name in Path(f"/proc/{k}/cmdline").read_bytes().decode(errors="replace"):
                out.append(int(k))
        except OSError:
            pass
    return out


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs, study, cwd = {}, {}, {}
    for spec in args.tree:
        name, _, rest = spec.partition("=")
        checkout, _, venv = rest.partition(":")
        if not (name and checkout and venv):
            sys.exit(f"--tree {spec!r}: expected NAME=CHECKOUT:VENV")
        study[name] = [f"{venv}/bin/study", "run", args.spec, "--ranks", str(args.ranks)]
        cwd[name] = checkout
        with open(out / f"{name}.stderr", "a") as log:
            jobs[name] = subprocess.Popen(
                [*study[name], "--out", str(out / name), "-q"],
                cwd=checkout,
                stderr=log,
                stdout=log,
                start_new_session=True,
            )
        _log(out, "START", name, f"{time.time():.3f}", checkout)
    deadline, signalled = _deadline(args.until), False
    running, loads = dict(jobs), {}
    while running:
        if deadline is not None and not signalled and time.time() >= deadline:
            for name, p in running.items():
                # to its mpiexec, as a batch system's trap does: an older `study run --ranks N`
                # (e654fc0) dies of SIGTERM itself without passing it on, and its ranks then lose
                # their run in flight (written to a closed pipe)
                for pid in _children(p.pid, "mpiexec") or [p.pid]:
                    os.kill(pid, signal.SIGTERM)
                _log(out, "SIGTERM", name, f"{time.time():.3f}")
            signalled = True
        for name, p in list(running.items()):
            if p.poll() is not None:
                _log(out, "EXIT", name, p.returncode, f"{time.time():.3f}")
                del running[name]
                if p.returncode == 0 and running and not signalled:
                    # done first: the same campaign again, into a scratch directory, keeps the load
                    # under which the other one runs the same (not measured)
                    scratch = out / f"{name}.load"
                    shutil.rmtree(scratch, ignore_errors=True)
                    loads[name] = subprocess.Popen(
                        [*study[name], "--out", str(scratch), "-q"],
                        cwd=cwd[name],
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                        start_new_session=True,
                    )
                    _log(out, "LOAD", name, f"{time.time():.3f}")
        time.sleep(1.0)
    for p in loads.values():
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    return 0


def _sessions(out: Path) -> dict:
    """Per campaign: the summed wall time of its sessions (START to EXIT, less LOST), their number."""
    started, total, lost = {}, {}, {}
    for line in (out / "sessions.log").read_text().splitlines():
        f = line.split()
        if f[0] == "LOST":  # LOST NAME SECONDS why: wall time of work lost and redone, not counted
            lost[f[1]] = lost.get(f[1], 0.0) + float(f[2])
        elif f[0] == "START":
            started[f[1]] = float(f[2])
        elif f[0] == "EXIT":
            t0 = started.pop(f[1])
            s, n = total.get(f[1], (0.0, 0))
            total[f[1]] = (s + float(f[3]) - t0, n + 1)
    for name, t0 in started.items():  # still running
        s, n = total.get(name, (0.0, 0))
        total[name] = (s + time.time() - t0, n + 1)
    return {name: (s - lost.get(name, 0.0), n) for name, (s, n) in total.items()}


_COLUMNS = ("label", "status", "wall_time", "collisions", "equilibration_collisions", "probe_wall_time")


def _rows(path: Path) -> dict:
    """label -> (status, wall_time, collisions, equilibration_collisions, probe_wall_time); a column
    an older commit's catalogue lacks is None."""
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
        have = {r[1] for r in db.execute("PRAGMA table_info(runs)")}
        cols = ", ".join(c if c in have else "NULL" for c in _COLUMNS)
        return {r[0]: r[1:] for r in db.execute(f"SELECT {cols} FROM runs")}


def summary(args) -> int:
    out = Path(args.out)
    sessions = _sessions(out)
    names = sorted(sessions)
    cats = {n: _rows(out / n / "catalogue.sqlite") for n in names}
    labels = sorted(set().union(*cats.values()), key=lambda s: (len(s), s))
    head = " | ".join(f"{n}: status, wall s, collisions" for n in names)
    print(f"| run | {head} |")
    print("|---" * (1 + len(names)) + "|")
    for label in labels:
        cells = []
        for n in names:
            st, wall, coll, _eq, _probe = cats[n].get(label, ("-", None, None, None, None))
            cells.append(f"{st}, {wall or 0:.0f}, {coll or 0:.4g}")
        print(f"| {label} | " + " | ".join(cells) + " |")
    print()
    for n in names:
        wall, k = sessions[n]
        rows = cats[n].values()
        done = [r for r in rows if r[0] == "done"]
        coll = sum((r[2] or 0) + (r[3] or 0) for r in rows if r[2])
        probes = [r[4] for r in done if r[4] is not None]
        print(
            f"{n}: {len(done)}/{len(rows)} runs done, {k} session(s), {wall:.0f} s of wall time, "
            f"{coll:.4g} pair collisions done (with equilibrations), {coll / wall / 1e6:.3f} M/s; "
            f"run wall time of the finished runs {sum(r[1] for r in done):.0f} s, probes "
            + (f"{sum(probes):.0f} s of it" if len(probes) == len(done) else "not recorded")
        )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="start or resume both campaigns; SIGTERM both at --until")
    r.add_argument("--tree", action="append", required=True, help="NAME=CHECKOUT:VENV (twice)")
    r.add_argument("--out", required=True)
    r.add_argument("--spec", default="jobs/luding2002.toml", help="relative to each checkout")
    r.add_argument("--ranks", type=int, default=1)
    r.add_argument("--until", help="UTC HH:MM: SIGTERM both then")
    s = sub.add_parser("summary", help="the sessions' wall times and both catalogues")
    s.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    return run(args) if args.cmd == "run" else summary(args)


if __name__ == "__main__":
    sys.exit(main())

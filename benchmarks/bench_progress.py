"""Progress and ETA of one run against what it really did (a script, not a test).

    python benchmarks/bench_progress.py --n 10000 --r 0.6 --tau-max 1000
    python benchmarks/bench_progress.py --n 10000 --r 0.6 --tau-max 1000 --csv progress.csv

Runs one run (nu = 0.25, tc = 1e-5 s, the sampling of jobs/demo.toml: 50 log-spaced samples from tau
= 0.01, equilibrate 100, probes energy and clusters) in-process through study.runner.RunSession and
records every progress report: the fraction the runner reports (``RunProgress.fraction``, the cost
model :meth:`study.spec.RunSpec.expected_cost`), the wall time and the collisions so far. At the end
the run's total CPU time W and collisions C are known, so each report is compared with

- the true fraction of the work: of the run's CPU time (t / W; CPU rather than wall time, whose share
  drifts on a loaded machine) and of the particle-collisions (equilibration included, as in the model);
- the ETA a single run gets from it at the coordinator's rate (``study.progress.eta``: remaining
  cost over cost done per wall second, i.e. ``t (1 - f) / f``) against the true remaining W - t.

The numba kernels are loaded first by a tiny run of the same spec (a campaign's helper process
loads them before its first run). Prints the ratios at every half decade of tau and their range
in the cluster regime (tau >= 10).
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time

import numpy as np

SPEC = """
[campaign]
name = "progress"
[scene]
n_particles = {n}
packing_fraction = 0.25
tc = 1e-5
restitution = {r}
seed = {seed}
equilibrate = {equilibrate}
[sampling]
tau_min = 0.01
tau_max = {tau_max}
samples = {samples}
[probes]
names = ["energy", "clusters"]
[checkpoint]
interval = 1e9
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--r", type=float, default=0.6)
    ap.add_argument("--tau-max", type=float, default=1000.0)
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--equilibrate", type=float, default=100.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", default=None, help="write every report (tau, fractions, ETA) here")
    args = ap.parse_args(argv)

    from study.progress import eta
    from study.runner import RunSession
    from study.spec import parse_spec

    text = SPEC.format(
        n=args.n,
        r=args.r,
        seed=args.seed,
        equilibrate=args.equilibrate,
        tau_max=args.tau_max,
        samples=args.samples,
    )
    (run,) = parse_spec(text, "progress.toml").runs
    # warm-up: load the numba kernels of this spec (a campaign's helper process has them loaded before
    # its first run, study.runner.warm_up); a tiny run of the same spec does it
    tiny = text.replace(f"n_particles = {args.n}", "n_particles = 400").replace(
        f"tau_max = {args.tau_max}", "tau_max = 1.0"
    )
    with tempfile.TemporaryDirectory() as tmp:
        os.mkdir(os.path.join(tmp, "runs"))
        RunSession(parse_spec(tiny, "tiny.toml").runs[0], tmp).execute()
    reports = []
    t_start = [None]

    def progress(d):
        now = time.process_time()  # CPU time: on a loaded machine the wall time's share drifts
        reports.append((now, d.phase, d.k, d.tau, d.fraction, d.collisions))

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        os.mkdir(os.path.join(tmp, "runs"))
        session = RunSession(run, tmp, progress=progress)
        t_start[0] = time.process_time()
        rec = session.execute()
        cpu = time.process_time() - t_start[0]
    wall = cpu
    total_pc = 2.0 * (rec.collisions + rec.equilibration_collisions)  # particle-collisions
    print(
        f"N = {args.n}, r = {args.r}, tau to {args.tau_max:g}: CPU {cpu:.1f} s (wall {rec.wall_time:.1f} s), "
        f"{rec.collisions + rec.equilibration_collisions} pair collisions "
        f"(model {run.expected_cost() / 2:.4g}, measured/model {total_pc / run.expected_cost():.3f}); "
        f"load average {load:.1f}"
    )
    rows = []
    for now, phase, k, tau, f, coll in reports:
        if phase != "cooling" or k < 1:
            continue
        t = now - t_start[0]
        g_wall, g_coll = t / wall, 2.0 * coll / total_pc
        left = eta(1.0 - f, f, t) if f > 0 else None
        true_left = wall - t
        rows.append(
            {
                "tau": tau,
                "fraction": f,
                "cpu_fraction": g_wall,
                "collision_fraction": g_coll,
                "fraction_over_cpu": f / g_wall,
                "eta_s": left,
                "true_remaining_s": true_left,
                "eta_over_true": (left / true_left) if left is not None and true_left > 0 else np.nan,
            }
        )
    print(
        f"{'tau':>8} {'reported':>9} {'CPU frac':>9} {'coll frac':>9} {'rep/CPU':>9} "
        f"{'ETA s':>8} {'true s':>8} {'ETA/true':>9}"
    )
    shown = set()
    for row in rows:
        dec = int(np.floor(np.log10(row["tau"]) * 2))  # every half decade
        if dec in shown and row is not rows[-1]:
            continue
        shown.add(dec)
        print(
            f"{row['tau']:8.3g} {row['fraction']:9.4f} {row['cpu_fraction']:9.4f} "
            f"{row['collision_fraction']:9.4f} {row['fraction_over_cpu']:9.3f} "
            f"{row['eta_s'] or float('nan'):8.1f} {row['true_remaining_s']:8.1f} {row['eta_over_true']:9.3f}"
        )
    late = [r for r in rows if r["tau"] >= 10.0 and r["true_remaining_s"] > 0.05 * wall]
    if late:
        fw = [r["fraction_over_cpu"] for r in late]
        fc = [r["fraction"] / r["collision_fraction"] for r in late]
        et = [r["eta_over_true"] for r in late]
        print(
            f"cluster regime (tau >= 10, until 5% of the wall time is left): reported/true fraction "
            f"{min(fw):.3f}-{max(fw):.3f} (of CPU time), {min(fc):.3f}-{max(fc):.3f} (of collisions); "
            f"ETA/true {min(et):.3f}-{max(et):.3f}"
        )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

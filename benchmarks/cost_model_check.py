"""The cost model against a finished campaign (a script, not a test): total and in-run fraction.

    python benchmarks/cost_model_check.py jobs/finite_size_large.toml finite_size_large

For every run file of the campaign directory it prints the measured work over
``RunSpec.expected_cost()`` (pair collisions of the equilibration and after t = 0, counted twice as the
model counts particle-collisions) and, at tau = 1, 10, 100, 300 and 600, the model's in-run fraction
``expected_cost(tau) / expected_cost()`` beside the true fraction of the run's collisions, which is
what progress and ETAs use.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import xarray as xr

from study.spec import load_spec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", help="the campaign spec (TOML)")
    ap.add_argument("directory", help="the campaign directory (its runs/*.nc)")
    args = ap.parse_args()
    runs = {r.run_id: r for r in load_spec(args.spec).runs}
    for path in sorted(Path(args.directory, "runs").glob("*.nc")):
        with xr.open_dataset(path) as ds:
            run = runs.get(ds.attrs.get("run_id"))
            if run is None:
                continue
            tau = ds["tau"].values
            collisions = ds["collisions"].values.astype(float)
        n = int(run.params["n_particles"])
        equilibration = run.equilibrate * n / 2
        total = equilibration + collisions[-1]
        picks = [k for k in np.searchsorted(tau, [1, 10, 100, 300, 600]) if k < len(tau)]
        fractions = " ".join(
            f"tau {tau[k]:.0f}: model {run.expected_cost(tau[k]) / run.expected_cost():.2f}"
            f" true {(equilibration + collisions[k]) / total:.2f}"
            for k in picks
        )
        print(
            f"N = {n} seed {run.params['seed']}: "
            f"measured / model {2 * total / run.expected_cost():.2f}; {fractions}"
        )


if __name__ == "__main__":
    main()

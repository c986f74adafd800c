"""What sets the size of each benchmark mode, and the fixed physics of the error study."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

SECTIONS = ("speed", "compile", "error", "probes")

#: Everything that sets the size of a benchmark, per mode. "full" is the version in docs/benchmarks.md.
MODES: dict[str, dict[str, Any]] = {
    "full": {
        "speed_n": (1_000, 10_000, 100_000, 1_000_000),
        "speed_nu": (0.05, 0.1, 0.25, 0.4, 0.55, 0.7),
        "speed_nu_n": 10_000,
        "speed_per_particle": 20.0,  # timed pair collisions per particle (r = 0.8: to tau ~ 35)
        "speed_min_collisions": 1_000_000,  # elastic rows: at least this many timed collisions
        "haff": {
            "n": (500, 1_000, 2_000, 4_000, 8_000),
            "seeds": 8,
            "base_n": 2_000,
            "tc": (0.0, 1e-6, 1e-4),
            "ref_n": 16_000,
            "ref_seeds": 8,
        },
        "cluster": {
            "n": (1_000, 2_000, 4_000, 8_000, 16_000),
            "seeds": 8,
            "base_n": 4_000,
            "tc": (1e-6, 1e-4),
            "equilibrate": (10.0, 200.0),
            "ref_n": 32_000,
            "ref_seeds": 8,
        },
        "probe_n": (10_000, 100_000),
        "probe_collisions": 1_000_000,
        "probe_rounds": 7,
        "sample_reps": 5,
        "probe_sample_n": (10_000, 100_000, 1_000_000),  # per-sample probe costs (cooled states cached)
        "probe_demo_r": (0.9, 0.6),  # runs of jobs/demo.toml with every probe timed
        "probe_first_call": True,  # first-call cost of each probe in a fresh process
    },
    "quick": {
        "speed_n": (1_000, 10_000, 30_000),
        "speed_nu": (0.05, 0.25, 0.7),
        "speed_nu_n": 4_000,
        "speed_per_particle": 20.0,
        "speed_min_collisions": 300_000,
        "haff": {
            "n": (250, 500, 1_000),
            "seeds": 4,
            "base_n": 500,
            "tc": (0.0,),
            "ref_n": 2_000,
            "ref_seeds": 4,
        },
        "cluster": {
            "n": (500, 1_000, 2_000),
            "seeds": 4,
            "base_n": 1_000,
            "tc": (1e-4,),
            "equilibrate": (),
            "ref_n": 4_000,
            "ref_seeds": 4,
        },
        "probe_n": (10_000,),
        "probe_collisions": 200_000,
        "probe_rounds": 5,
        "sample_reps": 3,
        "probe_sample_n": (10_000,),
        "probe_demo_r": (0.9,),
        "probe_first_call": True,
    },
    # a few seconds: for the test suite (checks the machinery, the numbers mean nothing)
    "smoke": {
        "speed_n": (300,),
        "speed_nu": (0.7,),
        "speed_nu_n": 300,
        "speed_per_particle": 10.0,
        "speed_min_collisions": 10_000,
        "haff": {
            "n": (100,),
            "seeds": 2,
            "base_n": 100,
            "tc": (0.0,),
            "ref_n": 200,
            "ref_seeds": 2,
        },
        "cluster": {
            "n": (150,),
            "seeds": 2,
            "base_n": 150,
            "tc": (),
            "equilibrate": (),
            "ref_n": 300,
            "ref_seeds": 2,
        },
        "probe_n": (500,),
        "probe_collisions": 10_000,
        "probe_rounds": 2,
        "sample_reps": 1,
        "probe_sample_n": (500,),
        "probe_demo_r": (),
        "probe_first_call": False,
    },
}

#: Physics of the error study (fixed: they define the quantities).
PACKING_FRACTION = 0.25
TC_PAPER = 1e-5  # s, Luding 2002
HAFF_R = 0.99
HAFF_TAUS = (1.0, 2.0, 3.0, 4.0, 5.0)
CLUSTER_R = 0.9
CLUSTER_SPD = (5, 10, 20)  # samples per decade of tau; nested grids 10^(k/spd)
BASE_SPD = 10
CLUSTER_LOG_TAU_MAX = 2.4  # tau_max = 251
FIT_LOG_TAU = (1.4, 2.4)  # decay-exponent window, log10 tau
CLUSTER_LOG_TAU = 2.0  # <M> at tau = 100
COUNT_LOG_TAU = (2.0, 2.4)  # P(C) over this tau interval
COUNT_MAX = 2000  # histogram bins 0..COUNT_MAX (last = overflow), as the collision_counts probe
BASE_EQUILIBRATE = 50.0  # elastic collisions per particle before t = 0
TARGETS = (0.01, 0.03, 0.10)
QUANTITIES = {
    "haff_energy": "E(tau=1..5), r=0.99, vs larger run",
    "haff_energy_theory": "E(tau=1..5), r=0.99, vs (1+tau)^-2",
    "decay_exponent": "slope of log E, tau=25..251, r=0.9",
    "mean_cluster_size": "<M> at tau=100, r=0.9",
    "pc_chi": "chi of Eq.(5), P(C) tau=100..251, r=0.9",
}

#: A progress sink: takes one line (the driver prefixes the elapsed time).
Log = Callable[[str], None]

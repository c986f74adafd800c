r"""Elastic hard spheres: Z from the collision rate and from the collisional virial against the
hard-sphere equation of state of Kolafa, Labik & Malijevsky (PCCP 6 (2004) 2335; reference/eos3d.py).

Two independent estimators of Z = P V / (N k T) from one equilibrium run (N spheres, zero momentum,
so ``k T = 2 K / (3 (N - 1))`` by equipartition over 3N - 3 degrees of freedom):

* collision rate: ``omega = 24 nu g vbar / (sqrt(pi) d)`` with ``vbar = sqrt(k T / m)`` and
  ``Z = 1 + 4 nu g`` (virial theorem), so ``Z_rate = 1 + omega sqrt(pi) d / (6 vbar)``
  (derivation in reference/eos3d.py);
* virial (bookkeeping ``"virial"``, ``virial_sum`` W = sum over collisions of sigma_ij |dP_ij|): the
  virial theorem in D = 3, ``P V = (1/3) <sum m v^2> + W / (3 t)``, with impulsive forces gives
  ``Z_vir = 1 + ((N - 1)/N) W / (2 K t)`` (the (N - 1)/N from k T as above, as in Kolafa & Rottner,
  Mol. Phys. 104 (2006) 3435, Eq. (Zvir)). The remaining O(1/N) ensemble difference (NVE against
  the N -> infinity reference) is ~1e-4 / N relative and not corrected.

Error bars: the run is cut into 10 consecutive time blocks (40 in the long version; each several
collisions per particle, much longer than the correlation time of the pressure); the standard error
of the mean is the block-to-block scatter (validation_support.block_mean_se). With 10 blocks that
estimate has 9 degrees of freedom, so "3 se" is a t test whose false alarms run at 1.5 % per check,
and the long runs' se estimates scattered by 3x between runs of the same length (0.00086-0.0024 at
nu = 0.4; docs/validation.md, session 16); the long version's 40 blocks (125-175 collisions per
particle each) give it 39. Each test asserts
``|Z - Z_KLM| < 3 se`` and that ``3 se`` is below a stated precision (else the statistics are too poor
for the test to mean anything); nothing else is tolerated. KLM's own error (< 4e-5 relative) is
negligible against se.

Default suite: N = 2000, 600-800 measured collisions per particle (2 C / N; 0.6-0.8 million
collisions) per density, 3 se < 0.6 %. ``--run-long``: N = 4000, 5000-7000 collisions per particle
(10-14 million collisions) per density, 3 se < 0.15 %, which also separates KLM from Carnahan-Starling at
nu = 0.3-0.4 (CS is 0.26-0.28 % low there); the CS deviation is printed in units of se.

nu = 0.5 lies just above freezing (0.494): the fluid is metastable but does not crystallise on these
time scales (nucleation needs nu >~ 0.53). It starts from the engine's fcc lattice (with vacancies),
which melts slowly there: measured at N = 2000, Z over successive blocks
(each block 200 collisions per particle, 2 C / N) rises 10.3, 10.6, 11.0, 11.8, 12.3,
12.9 and stays at 13.0 from ~1400 on (at nu = 0.45 the lattice melts within 200-400). Hence 2000
(3000) equilibration collisions per particle at nu = 0.5.
"""

import math

import numpy as np
import pytest
from reference.eos3d import z_carnahan_starling, z_klm
from validation_support import block_mean_se

from solver import Scene, Simulation, enskog_rate

BLOCKS = 10
#: blocks of the long version (5000-7000 measured collisions per particle)
BLOCKS_LONG = 40
#: nu -> (equilibration collisions per particle, measured collisions per particle)
PLAN_QUICK = {0.1: (100, 600), 0.2: (100, 600), 0.3: (100, 600), 0.4: (200, 800), 0.5: (2000, 800)}
PLAN_LONG = {0.1: (400, 5000), 0.2: (400, 5000), 0.3: (400, 5000), 0.4: (800, 6000), 0.5: (3000, 7000)}


def measure_z(n, nu, n_eq, n_meas, seed, blocks=BLOCKS):
    """Run one elastic equilibrium simulation; returns a dict of Z estimates, their errors from
    ``blocks`` time blocks and the collision count."""
    scene = Scene(n, packing_fraction=nu, restitution=1.0, tc=0.0, seed=seed, dimension=3)
    sim = Simulation(scene, bookkeeping={"virial"})
    sim.equilibrate(n_eq)
    K = sim.kinetic_energy()
    m = float(sim.masses[0])
    d = scene.diameter
    kT = 2 * K / (3 * (n - 1))
    vbar = math.sqrt(kT / m)
    t_total = n_meas / enskog_rate(nu, sim.vbar, d, 3)  # about n_meas collisions per particle
    z_vir, z_rate, durations = [], [], []
    for b in range(blocks):
        t_a, w_a, c_a = sim.t, sim.virial_sum, sim.collisions
        sim.advance_to(t_total * (b + 1) / blocks)
        dt = sim.t - t_a
        z_vir.append(1 + (n - 1) / n * (sim.virial_sum - w_a) / (2 * K * dt))
        rate = 2 * (sim.collisions - c_a) / (n * dt)
        z_rate.append(1 + rate * math.sqrt(math.pi) * d / (6 * vbar))
        durations.append(dt)
    assert abs(sim.kinetic_energy() / K - 1) < 1e-11, "elastic energy not conserved"
    zv, sev = block_mean_se(np.array(z_vir), np.array(durations))
    zr, ser = block_mean_se(np.array(z_rate), np.array(durations))
    return {"z_vir": zv, "se_vir": sev, "z_rate": zr, "se_rate": ser, "collisions": sim.collisions}


def _check(nu, res, precision, tag):
    z_ref = float(z_klm(nu))
    z_cs = float(z_carnahan_starling(nu))
    lines = []
    for key in ("rate", "vir"):
        z, se = res[f"z_{key}"], res[f"se_{key}"]
        lines.append(
            f"[eos3d {tag}] nu={nu}: Z_{key} = {z:.5f} +- {se:.5f} ({res['collisions']} collisions); "
            f"KLM {z_ref:.5f} ({100 * (z / z_ref - 1):+.3f} %, {(z - z_ref) / se:+.2f} se); "
            f"CS {z_cs:.5f} ({(z - z_cs) / se:+.2f} se)"
        )
    print("\n" + "\n".join(lines))
    for key in ("rate", "vir"):
        z, se = res[f"z_{key}"], res[f"se_{key}"]
        assert 3 * se / z_ref < precision, f"Z_{key}: statistics too poor for a {100 * precision} % test"
        assert abs(z - z_ref) < 3 * se, f"Z_{key} = {z:.5f} +- {se:.5f} against KLM {z_ref:.5f}"


@pytest.mark.parametrize("nu", sorted(PLAN_QUICK))
def test_z_3d_against_kolafa_labik_malijevsky(nu):
    n_eq, n_meas = PLAN_QUICK[nu]
    _check(nu, measure_z(2000, nu, n_eq, n_meas, seed=41), 0.006, "quick")


@pytest.mark.long
@pytest.mark.parametrize("nu", sorted(PLAN_LONG))
def test_z_3d_against_kolafa_labik_malijevsky_precise(nu):
    n_eq, n_meas = PLAN_LONG[nu]
    _check(nu, measure_z(4000, nu, n_eq, n_meas, seed=43, blocks=BLOCKS_LONG), 0.0015, "long")

"""A checkpoint write killed by SIGKILL leaves the previous checkpoint complete and loadable.

A child process writes checkpoints of one state over and over under the same name (each with its
generation number and a large payload, so that most of its time is spent inside a write); the test
kills it with SIGKILL and then loads the file: it must always be a complete checkpoint, whose state is
the child's and whose payload is entirely that of one generation
(solver.Simulation.save_checkpoint writes through solver.atomic.atomic_path).

Half the kills fall at random moments; the other half are aimed at a write: the test waits until the
write's temporary file appears and kills then. Random kills alone may all miss the writes where the
file system makes the time between writes (the directory fsync after each rename) longer than the
writes themselves, so the aimed ones make sure interrupted writes are seen.
"""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from solver import Scene, Simulation
from solver.atomic import is_temporary

N = 4000
PAYLOAD = 2_000_000  # float64 values per checkpoint (16 MB): a write takes a while

CHILD = f"""
import sys
import numpy as np
from solver import Scene, Simulation

path, ready = sys.argv[1], sys.argv[2]
sim = Simulation(Scene({N}, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=7))
sim.equilibrate(2)
gen = 0
while True:
    extra = {{"generation": np.array([gen]), "payload": np.full({PAYLOAD}, float(gen))}}
    sim.save_checkpoint(path, extra=extra)
    if gen == 0:
        open(ready, "w").close()
    gen += 1
"""


def _reference_state():
    sim = Simulation(Scene(N, packing_fraction=0.25, restitution=0.6, tc=1e-5, seed=7))
    sim.equilibrate(2)
    return sim


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_during_checkpoint_writes_leaves_a_complete_checkpoint(tmp_path):
    ref = _reference_state()
    path = tmp_path / "run.ckpt.h5"
    rng = np.random.default_rng(12)
    caught_mid_write = 0
    generations = []
    for attempt in range(6):
        ready = tmp_path / f"ready{attempt}"
        child = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(ready)])
        try:
            deadline = time.monotonic() + 120.0
            while not ready.exists():
                assert child.poll() is None, f"the writer died with code {child.returncode}"
                assert time.monotonic() < deadline, "the writer did not write its first checkpoint"
                time.sleep(0.02)
            if attempt % 2 == 0:  # at a random moment
                time.sleep(float(rng.uniform(0.05, 1.0)))
            else:  # aimed at a write: as soon as its temporary file is seen
                time.sleep(float(rng.uniform(0.05, 0.3)))
                while not any(is_temporary(p) for p in tmp_path.iterdir()):
                    assert time.monotonic() < deadline, "no write's temporary file was ever seen"
                    time.sleep(0.0005)
            os.kill(child.pid, signal.SIGKILL)
        finally:
            child.kill()
            child.wait()
        assert child.returncode == -signal.SIGKILL
        temps = [p for p in tmp_path.iterdir() if is_temporary(p)]
        caught_mid_write += bool(temps)
        for p in temps:  # what the coordinator removes at a restart
            p.unlink()
        sim = Simulation.from_checkpoint(path)
        gen = int(sim.checkpoint_extra["generation"][0])
        payload = sim.checkpoint_extra["payload"]
        assert payload.shape == (PAYLOAD,) and np.all(payload == float(gen)), "a mixed or partial payload"
        assert np.array_equal(sim.positions, ref.positions) and np.array_equal(sim.velocities, ref.velocities)
        assert sim.collisions == ref.collisions and sim.t == ref.t
        generations.append(gen)
        path.unlink()
    # kills fell inside writes (a temporary file was left): the test saw interrupted writes
    print(f"{caught_mid_write} of 6 kills hit a write (generations {generations})")
    assert caught_mid_write >= 1, f"no kill hit a write (generations {generations})"

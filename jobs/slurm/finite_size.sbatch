#!/bin/bash
# The finite-size campaign (jobs/finite_size.toml) on a SLURM cluster: 288 runs (N = 1e4-1e6,
# r = 0.9/0.8/0.6, tau to 4000) on 16 ranks (rank 0 coordinates and runs too). Longest runs first:
# the twelve N = 1e6 runs start at once (expected 0.75 h, 1.25 h, 2.1 h each for r = 0.9, 0.8, 0.6 at
# the engine's 0.35 M collisions/s; the luding2002 campaign ran at about half the engine speed with
# all its probes, so allow twice that), and the smaller runs fill the other ranks. Expected cost:
# 4.0e10 pair collisions, 26 core-hours at engine speed (~50 with the campaign's overhead), ~3-4 h of
# wall time on 16 ranks. It resubmits itself until every run is done: 1200 s before the time limit
# the runs in flight are checkpointed and the job exits with 75; the next job continues them, bit for
# bit (jobs/slurm/campaign.sbatch; docs/campaigns.md, "Slurm and time limits"). The margin covers
# the longest wait for a stop: an N = 1e6 run's equilibration (1e8 pair collisions, ~290 s at the
# engine's 0.35 M/s; no probes run in it), 4x over; a stop elsewhere waits for the engine's next
# synchronisation, 5e7 events, about a minute at N = 1e6.
#
#   sbatch jobs/slurm/finite_size.sbatch           # from the repository root
#   study status finite_size                       # from a login node, at any time
#   study report finite_size                       # when done
# With the cluster's MPI (mpi4py built against it, see docs/campaigns.md, "Using the cluster's own MPI"):
#   LAUNCHER=srun sbatch jobs/slurm/finite_size.sbatch
#
#SBATCH --job-name=finite_size
#SBATCH --ntasks=16
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=4G
#SBATCH --time=12:00:00
#SBATCH --signal=B:USR1@1200
#SBATCH --output=%x-%j.out

SPEC=jobs/finite_size.toml
OUT=finite_size
cd "${SLURM_SUBMIT_DIR:-.}" || exit 2
# shellcheck source=jobs/slurm/campaign.sbatch
source jobs/slurm/campaign.sbatch

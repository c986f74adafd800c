#!/bin/bash
# The Luding (2002) campaign on a Slurm cluster: 12 runs, one rank each (rank 0 coordinates and runs
# too). It resubmits itself until every run is done: 300 s before the time limit the runs in flight
# are checkpointed and the job exits with 75; the next job continues them, bit for bit
# (jobs/slurm/campaign.sbatch explains the mechanism; docs/campaigns.md, "Slurm and time limits").
#
#   sbatch jobs/slurm/luding2002.sbatch            # from the repository root
#   study status luding2002                        # from a login node, at any time
#
# The margin: a stop is made at the engine's next synchronisation (seconds), but waits for an
# equilibration in progress: 1e7 pair collisions per run, 15-35 s on the 2-core machine of
# jobs/luding2002/README.md. 300 s covers it on a core several times slower, plus the checkpoints.
# With the cluster's MPI (mpi4py built against it, docs/campaigns.md, "Using the cluster's own MPI"):
#   LAUNCHER=srun sbatch jobs/slurm/luding2002.sbatch
#
#SBATCH --job-name=luding2002
#SBATCH --ntasks=12
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=2G
#SBATCH --time=48:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --output=%x-%j.out

SPEC=jobs/luding2002.toml
OUT=luding2002
cd "${SLURM_SUBMIT_DIR:-.}" || exit 2
# shellcheck source=jobs/slurm/campaign.sbatch
source jobs/slurm/campaign.sbatch

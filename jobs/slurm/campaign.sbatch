#!/bin/bash
# A coolgas campaign on Slurm that survives its time limit: the job resubmits itself until every run
# is done (docs/campaigns.md, "Slurm and time limits").
#
#   SPEC=jobs/demo.toml OUT=demo sbatch jobs/slurm/campaign.sbatch    # from the repository root
#   study status demo                                                 # from a login node, any time
#
# How it works. --signal=B:USR1@300 makes Slurm send USR1 to this batch shell 300 s before the time
# limit. The trap below passes it on as SIGTERM to the job step (mpiexec, or srun, which forward it to
# every rank; each rank forwards it to the helper process running its run). On SIGTERM every run in
# flight is checkpointed within seconds (at the engine's next synchronisation, every 50 N events),
# rank 0 writes the catalogue, and `study run` exits
# with 75 ("resubmit me"). This script then submits itself again, to start after this job ends
# (--dependency=afterany), and the next job continues the checkpointed runs bit for bit. It stops on
# exit code 0 (campaign done), on any other code (1: a run failed, see `study status`; 2: bad spec;
# 3: directory locked), after MAX_RESUBMITS resubmissions, and when the job is cancelled (scancel
# sends SIGTERM to this shell: the runs are checkpointed, nothing is resubmitted).
#
# The margin (300 s here) must cover a run's equilibration (a stop waits for one in progress; with
# fixed-length counting windows, also an open window: docs/campaigns.md, "Slurm and
# time limits", shows how to estimate both) plus writing the checkpoints. USR1, not TERM,
# keeps a time limit apart from a cancellation. `--signal=TERM@300` (without B:) works too: Slurm then
# signals the ranks directly, they exit with 75 and this script resubmits.
#
# [stop] wall_time in the spec is a budget per run, summed over all the jobs a run spans: it need not
# be below the job's --time (a run continues in the next job). RUN_WALL_TIME=SECONDS overrides it for
# every run (study run --wall-time) without editing the spec; the run ids do not change.
#
#SBATCH --job-name=coolgas
#SBATCH --ntasks=4
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=2G
#SBATCH --time=24:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --output=%x-%j.out

set -uo pipefail # not -e: the exit code of the job step decides what happens next

SPEC=${SPEC:-jobs/demo.toml}
OUT=${OUT:-$(basename "$SPEC" .toml)}
VENV=${VENV:-.venv}
LAUNCHER=${LAUNCHER:-mpiexec}      # mpiexec: the mpich wheel's Hydra; srun: the cluster's MPI
MAX_RESUBMITS=${MAX_RESUBMITS:-20} # cap of the chain of jobs
STUDY_RESUBMITS=${STUDY_RESUBMITS:-0}
RUN_WALL_TIME=${RUN_WALL_TIME:-}
EXIT_RESUBMIT=75 # `study run`: stopped by SIGTERM, runs checkpointed (study run --help)

cd "${SLURM_SUBMIT_DIR:-.}" || exit 2
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1

# Inside a job $0 is Slurm's copy of the script (good for resubmitting); for messages, the original.
script=$(scontrol show job "${SLURM_JOB_ID:-none}" 2>/dev/null | sed -n 's/^ *Command=//p')
script=${script:-$0}

args=(run "$SPEC" --out "$OUT")
if [[ -n $RUN_WALL_TIME ]]; then
    args+=(--wall-time "$RUN_WALL_TIME")
fi

step=""
trapped=0
time_limit=0
cancelled=0
# shellcheck disable=SC2317,SC2329  # a trap handler: invoked indirectly (SC2329 from shellcheck 0.11 on)
forward_term() { # pass SIGTERM on to the job step (it checkpoints and exits with 75)
    trapped=1
    if [[ -n $step ]]; then
        kill -TERM "$step" 2>/dev/null || true
    fi
}
# shellcheck disable=SC2317,SC2329  # a trap handler: invoked indirectly (SC2329 from shellcheck 0.11 on)
on_usr1() {
    time_limit=1
    echo "$(date -Is) campaign.sbatch: time limit near: stopping the campaign (checkpoints)" >&2
    forward_term
}
# shellcheck disable=SC2317,SC2329  # a trap handler: invoked indirectly (SC2329 from shellcheck 0.11 on)
on_term() {
    if ((!time_limit)); then
        cancelled=1
        echo "$(date -Is) campaign.sbatch: SIGTERM (job cancelled?): stopping, no resubmission" >&2
    fi
    forward_term
}
trap on_usr1 USR1
trap on_term TERM

if [[ $LAUNCHER == srun ]]; then
    srun "$VENV/bin/python" -m mpi4py -m study.cli "${args[@]}" &
else
    "$VENV/bin/mpiexec" -n "${SLURM_NTASKS:-1}" "$VENV/bin/python" -m mpi4py -m study.cli "${args[@]}" &
fi
step=$!

# A trapped signal interrupts `wait` (status > 128): wait again for the step's own exit code.
rc=0
last=0
while :; do
    trapped=0
    wait "$step"
    rc=$?
    if ((rc == 127 && last > 128)); then # the step had ended as the signal came: its status was taken
        rc=$last
        break
    fi
    if ((!trapped || rc <= 128)); then
        break
    fi
    last=$rc
done
step=""

"$VENV/bin/study" status "$OUT" || true

if ((rc == 0)); then
    echo "$(date -Is) campaign.sbatch: campaign $OUT is complete (after $STUDY_RESUBMITS resubmissions)"
    exit 0
fi
# 75: stopped by the signal, runs checkpointed. > 128 after USR1: a rank was killed before it could
# handle SIGTERM (it was starting); what it did is in its checkpoints, resuming is safe.
if ((rc != EXIT_RESUBMIT && !(time_limit && rc > 128))); then
    echo "$(date -Is) campaign.sbatch: study run exited with $rc: not resubmitting (study run --help)" >&2
    exit "$rc"
fi
if ((cancelled)); then
    echo "$(date -Is) campaign.sbatch: cancelled; resume with: sbatch $script" >&2
    exit "$rc"
fi
if ((STUDY_RESUBMITS >= MAX_RESUBMITS)); then
    echo "$(date -Is) campaign.sbatch: $MAX_RESUBMITS resubmissions done, stopping the chain;" \
        "resume with: sbatch $script" >&2
    exit "$rc"
fi
next=$(sbatch --parsable --dependency="afterany:${SLURM_JOB_ID:?not inside a Slurm job}" \
    --export="ALL,STUDY_RESUBMITS=$((STUDY_RESUBMITS + 1))" "$0") || {
    echo "$(date -Is) campaign.sbatch: sbatch failed; resume with: sbatch $script" >&2
    exit "$rc"
}
echo "$(date -Is) campaign.sbatch: campaign $OUT not finished: resubmitted as job $next" \
    "(resubmission $((STUDY_RESUBMITS + 1)) of at most $MAX_RESUBMITS)"
exit "$rc"

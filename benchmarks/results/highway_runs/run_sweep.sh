#!/bin/sh
# The committed Highway sweep: default runs (20000 steps, 30 common evaluation episodes, a
# checkpoint every 5000 steps), d in priority order, one seed, one worker at niceness 19.
# Resumable: rerun this script; finished runs (highway-runs/*.json) are not trained again.
# More seeds or values of d later: same command with --seeds 3 / a longer --d list.
cd "$(dirname "$0")/../../.." || exit 1
export PYTHONPATH="$PWD" XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
       OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
exec nice -n 19 /work/main/.venv/bin/corridor reproduce highway \
    --d "${D:-0,-10,10,2,-2}" --seeds "${SEEDS:-1}" --steps 20000 --eval-episodes 30 \
    --curve-every 5000 --workers 1 --out benchmarks/results/highway_runs

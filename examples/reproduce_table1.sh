#!/usr/bin/env bash
# Reproduce the INTERACTION rows of Table 1 (Zipfl et al., ITSC 2022) on real INTERACTION recordings:
# convert, build-graphs, baselines, the paper's five models with the paper's training protocol, eval.
#
#   examples/reproduce_table1.sh [DATA_ROOT] [WORKSPACE]
#
#   DATA_ROOT  INTERACTION folder (recorded_trackfiles/ and maps/), default ../shared/data/interaction
#   WORKSPACE  default sgpred-table1; the report lands in WORKSPACE/reports/table1.{txt,md}
#
# Environment (all optional):
#   PROTOCOL=paper  paper: the paper's protocol; fast: the one-cycle protocol (train --protocol fast:
#                its own epoch budget and peak rate unless EPOCHS is given; docs/training.md "Protocols")
#   EPOCHS=      maximum epochs; empty = the protocol's (paper: 200, early stopping after 25 epochs
#                without improvement; fast: its budget). EPOCHS=2 is a smoke test of the whole pipeline.
#   BATCH=       batch size; empty = sgpred's default (see docs/training.md), 1 = the paper exactly
#   EVERY=1      keep every K-th target frame (train, baselines and eval all use the same)
#   SEED=0       split and initialisation seed
#   SEEDS=       several seeds, e.g. "0 1 2": every model is trained once per seed (runs <name>-seed<k>,
#                two sweeps: Single Step with and without edge data, Recurrent 15/10/5) and eval
#                reports mean +- std over them (the scale run: EVERY=10 SEEDS="0 1 2")
#   DEVICE=auto  auto | cpu | cuda
#   WORKERS=1    processes for convert / build-graphs
#   JOBS=        runs of a SEEDS sweep side by side (sgpred -j); empty = one per usable core
#   THREADS=     CPU threads per training run (train --threads); empty = sgpred's choice
#   SGPRED=sgpred  the command to run (e.g. ".venv/bin/sgpred")
#
# The split is by scene (recording), seeded, recorded in every run folder; the baselines use the same
# split and target nodes, and eval checks that each model is compared with them on its own nodes.
# Reruns skip every stage whose inputs and parameters did not change; an interrupted training run
# continues with the same command plus RESUME=1.
set -euo pipefail

DATA=${1:-../shared/data/interaction}
WS=${2:-sgpred-table1}
SGPRED=${SGPRED:-sgpred}
PROTOCOL=${PROTOCOL:-paper}
EPOCHS=${EPOCHS:-}
EVERY=${EVERY:-1}
SEED=${SEED:-0}
DEVICE=${DEVICE:-auto}
WORKERS=${WORKERS:-1}

if [ ! -d "$DATA" ]; then
    echo "error: $DATA: no INTERACTION folder here (pass it as the first argument)" >&2
    exit 1
fi

sg() { $SGPRED -w "$WS" --seed "$SEED" -j "$WORKERS" "$@"; }
# without -j (JOBS empty): a sweep picks its own schedule
sg_nojobs() { $SGPRED -w "$WS" --seed "$SEED" ${JOBS:+-j "$JOBS"} "$@"; }
train_opts=(--protocol "$PROTOCOL" --every "$EVERY" --device "$DEVICE" --dataset interaction)
if [ -n "$EPOCHS" ]; then train_opts+=(--epochs "$EPOCHS"); fi
if [ -n "${BATCH:-}" ]; then train_opts+=(--batch-size "$BATCH"); fi
if [ -n "${RESUME:-}" ]; then train_opts+=(--resume); fi
if [ -n "${THREADS:-}" ]; then train_opts+=(--threads "$THREADS"); fi

# One seed: one model at a time, sgpred's default run names (single, recurrent5, ...-fast, ...).
train_one() { sg train "$@" "${train_opts[@]}"; }

# Several seeds (SEEDS): one sweep per model over its Table 1 variants and the seeds, so that the runs
# keep every core busy to the end (sgpred.training.sweep: side by side, one thread each); run names are
# sgpred's defaults with -seed<k> (e.g. recurrent15-every10-fast-seed0).
train_sweep() {
    local table=$1; shift
    mkdir -p "$WS/sweeps"
    printf '[sweep]\n%s\n' "$table" > "$WS/sweeps/$1.toml"
    sg_nojobs train --config "$WS/sweeps/$1.toml" --seeds "$(echo $SEEDS | tr ' ' ',')" --model "$@" \
        "${train_opts[@]}"
}

START=$(date +%s)
step() { printf '\n== %s (%s)\n' "$1" "$(date +%H:%M:%S)"; SECONDS=0; }
took() { printf '== %s took %d s\n' "$1" "$SECONDS"; }

step "convert"
sg convert interaction "$DATA"
took "convert"
step "build-graphs"
sg build-graphs
took "build-graphs"
step "baselines"
sg baselines --dataset interaction --every "$EVERY"
took "baselines"

if [ -z "${SEEDS:-}" ]; then
    step "train Single Step"
    train_one --model single
    took "train Single Step"
    step "train Single Step (no edge data)"
    train_one --model single --no-edge-data
    took "train Single Step (no edge data)"
    for T in 5 10 15; do
        step "train Recurrent$T"
        train_one --model recurrent --seq "$T"
        took "train Recurrent$T"
    done
else
    step "train Single Step, with and without edge data (seeds $SEEDS)"
    train_sweep "edge_data = [true, false]" single
    took "train Single Step"
    step "train Recurrent15, 10, 5 (seeds $SEEDS)"
    train_sweep "seq = [15, 10, 5]" recurrent
    took "train Recurrent"
fi

step "eval"
sg eval --report table --out "$WS/reports/table1.txt"
sg eval --report markdown --out "$WS/reports/table1.md" > /dev/null
took "eval"
echo
echo "Table 1: $WS/reports/table1.txt and $WS/reports/table1.md"
echo "total wall time: $(( $(date +%s) - START )) s (protocol $PROTOCOL, load $(cut -d' ' -f1-3 /proc/loadavg))"

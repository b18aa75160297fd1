#!/usr/bin/env bash
# Experiments beyond the paper on real INTERACTION recordings (issue 17): which relation matters, graph
# density, node features, longer horizons, the lateral component, and leave-one-location-out.
#
#   examples/beyond_the_paper.sh [DATA_ROOT] [WORKSPACE]
#
#   DATA_ROOT  INTERACTION folder (recorded_trackfiles/ and maps/; the official validation list when it
#              has one), default ../shared/data/interaction-full
#   WORKSPACE  default sgpred-beyond. Point it at the workspace examples/reproduce_table1.sh made with
#              EVERY=10 SEEDS="0 1 2" to reuse its graphs, baselines and its Single Step and Recurrent5
#              runs as the "all relations" rows (finished runs are skipped, not retrained).
#
# Environment (all optional):
#   PROTOCOL=paper the training protocol (paper or fast, sgpred train --protocol); fast runs are named
#                  <name>-fast-seed<k>, so both protocols' runs can share one workspace
#   EPOCHS=        maximum epochs (paper: 200 with early stopping after 25; fast: the model's preset
#                  budget unless given)
#   HISTORY_WARMUP= train --history-warmup for every run (empty: each model's preset); 0 turns the
#                  recurrent preset's warm-up off
#   EVERY=10       every K-th target frame (close to the paper's 13,603 training graphs)
#   SEEDS=0,1,2    seeds of every run (a sweep: <name>-seed<k>); eval reports mean +- std and intervals
#   WORKERS=2      runs of a sweep side by side (each gets cores / WORKERS threads)
#   PARTS="ablation density features horizons lateral lolo"   the experiments to run, in order
#   SGPRED=sgpred  the command to run (e.g. ".venv/bin/sgpred")
#   PYTHON=python3 the Python with sgpred installed (the leave-one-location-out tables)
#
# Reports land in WORKSPACE/reports/: ablation-single$P.md, ablation-recurrent5$P.md, density.md,
# features.md, horizons.md, lateral.md, and the leave-one-location-out tables under WORKSPACE-lolo/reports/
# (leave_one_location_out.md; gap.md: trained with and without the location, on its test recordings).
# Reruns skip every finished stage and run; an interrupted training continues with RESUME=1.
set -euo pipefail

DATA=${1:-../shared/data/interaction-full}
WS=${2:-sgpred-beyond}
SGPRED=${SGPRED:-sgpred}
PYTHON=${PYTHON:-python3}
PROTOCOL=${PROTOCOL:-paper}
EPOCHS=${EPOCHS:-}
EVERY=${EVERY:-10}
SEEDS=${SEEDS:-0,1,2}
WORKERS=${WORKERS:-2}
PARTS=${PARTS:-ablation density features horizons lateral lolo}

if [ ! -d "$DATA" ]; then
    echo "error: $DATA: no INTERACTION folder here (pass it as the first argument)" >&2
    exit 1
fi

sg() { $SGPRED -w "$WS" "$@"; }
case $PROTOCOL in
    paper) P=""; EPOCHS=${EPOCHS:-200} ;;
    fast) P="-fast" ;;
    *) echo "error: PROTOCOL=$PROTOCOL: expected paper or fast" >&2; exit 2 ;;
esac
train_opts=(--protocol "$PROTOCOL" --every "$EVERY" --dataset interaction --device cpu --seeds "$SEEDS")
if [ -n "$EPOCHS" ]; then train_opts+=(--epochs "$EPOCHS"); fi
if [ -n "${HISTORY_WARMUP:-}" ]; then train_opts+=(--history-warmup "$HISTORY_WARMUP"); fi
if [ -n "${RESUME:-}" ]; then train_opts+=(--resume); fi
train() { sg -j "$WORKERS" train "$@" "${train_opts[@]}"; }
# The runs of this protocol whose names match a glob (a paper report leaves out the *-fast-seed<k> runs).
runs_named() {
    local pattern=$1
    (cd "$WS/runs" && ls -d $pattern 2>/dev/null) | if [ -n "$P" ]; then grep -- "$P-seed" ; else grep -v -- "-fast-seed"; fi || true
}
report() { local kind=$1 out=$2; shift 2; sg eval "$@" --report "$kind" --out "$WS/reports/$out"; }

step() { printf '\n== %s (%s)\n' "$1" "$(date +%H:%M:%S)"; SECONDS=0; }
took() { printf '== %s took %d s\n' "$1" "$SECONDS"; }
wants() { [[ " $PARTS " == *" $1 "* ]]; }
if [ -n "$P" ] && wants lolo; then
    echo "error: PARTS has lolo: leave one location out runs the paper protocol only (PROTOCOL=paper)" >&2
    exit 2
fi

step "convert, build-graphs, baselines"
sg convert interaction "$DATA"
sg build-graphs
sg baselines --dataset interaction --every "$EVERY"
mkdir -p "$WS/reports"
took "convert, build-graphs, baselines"

# Relation ablation: each type dropped, each alone, no edges at all, and edges without their data.
# The "all relations" rows are single$P-seed<k> / recurrent5$P-seed<k> (P: "" or "-fast").
ablate() {
    local name=$1; shift
    train --name "$name$P" "$@"
    train --name "$name-noedge$P" --no-edge-data "$@"
    for rel in lat,int lon,int lon,lat lon lat int none; do
        train --name "$name-rel-${rel//,/-}$P" --relations "$rel" "$@"
    done
}
if wants ablation; then
    step "relation ablation: Single Step"
    ablate single --model single
    report ablation-markdown ablation-single$P.md $(runs_named "single$P-seed*") $(runs_named "single-noedge$P-seed*") \
        $(runs_named "single-rel-*-seed*")
    took "relation ablation: Single Step"
    step "relation ablation: Recurrent5"
    ablate recurrent5 --model recurrent --seq 5
    report ablation-markdown ablation-recurrent5$P.md $(runs_named "recurrent5$P-seed*") \
        $(runs_named "recurrent5-noedge$P-seed*") $(runs_named "recurrent5-rel-*-seed*")
    took "relation ablation: Recurrent5"
fi

# Graph density: the k nearest relations per node and type, and the relation range swept.
if wants density; then
    step "graph density"
    for k in 1 2 3; do
        sg build-graphs --k-nearest "$k" --out "$WS/graphs-k$k"
        train --name "single-k$k$P" --model single --graphs "$WS/graphs-k$k"
    done
    for d in 25 100; do
        sg build-graphs --max-distance "$d" --out "$WS/graphs-d$d"
        train --name "single-d$d$P" --model single --graphs "$WS/graphs-d$d"
    done
    report ablation-markdown density$P.md $(runs_named "single$P-seed*") $(runs_named "single-k?$P-seed*") \
        $(runs_named "single-d*-seed*")
    took "graph density"
fi

# Node features beyond class and speed, each added alone.
if wants features; then
    step "node features"
    for group in heading lane_position lanes size; do
        sg build-graphs --node-features "type,speed,$group" --out "$WS/graphs-$group"
        train --name "single-$group$P" --model single --graphs "$WS/graphs-$group"
    done
    report ablation-markdown features$P.md $(runs_named "single$P-seed*") $(runs_named "single-heading$P-seed*") \
        $(runs_named "single-lane_position$P-seed*") $(runs_named "single-lanes$P-seed*") \
        $(runs_named "single-size$P-seed*")
    took "node features"
fi

# Horizons and the lateral component: one build with labels at 0.5 / 1 / 2 / 3 s and the 2-D labels.
if wants horizons || wants lateral; then
    sg build-graphs --horizons 0.5,1,2,3 --lateral --out "$WS/graphs-targets"
fi
if wants horizons; then
    step "horizons"
    train --name "single-hall$P" --model single --graphs "$WS/graphs-targets" --horizon all
    train --name "recurrent5-hall$P" --model recurrent --seq 5 --graphs "$WS/graphs-targets" --horizon all
    report horizons horizons$P.md $(runs_named "*-hall-seed*")
    took "horizons"
fi
if wants lateral; then
    step "lateral component"
    train --name "single-lateral$P" --model single --graphs "$WS/graphs-targets" --lateral
    train --name "recurrent5-lateral$P" --model recurrent --seq 5 --graphs "$WS/graphs-targets" --lateral
    report lateral lateral$P.md $(runs_named "*-lateral-seed*")
    took "lateral component"
fi

if wants lolo; then
    step "leave one location out"
    EPOCHS=$EPOCHS EVERY=$EVERY SEEDS="${SEEDS//,/ }" SGPRED=$SGPRED PYTHON=$PYTHON \
        "$(dirname "$0")/leave_one_location_out.sh" "$DATA" "$WS-lolo"
    # The cost of never seeing a location: the ablation's Single Step runs (trained with it) against
    # the runs trained without it, on that location's test recordings.
    if [ -n "$(runs_named "single-seed*")" ]; then
        "$PYTHON" "$(dirname "$0")/leave_one_location_out_gap.py" "$WS" "$WS-lolo" --seeds "$SEEDS" \
            --out "$WS-lolo/reports/gap.md"
    fi
    took "leave one location out"
fi

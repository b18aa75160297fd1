#!/usr/bin/env bash
# The forecast model's two real-data experiments of issue 24 (examples/forecast_results.md, sections
# "Relation ablation" and "Leave one location out"):
#
#   1. relation ablation: forecast runs alike but for --relations / --no-edge-data, scored by
#      `eval --report forecast`, whose ablation table gives each variant's minFDE_6 difference to the
#      all-relations run with a paired scene-bootstrap interval;
#   2. leave one location out: the forecast model trained on two of the three interaction-full locations
#      (a workspace of those two only, official split there), scored with the baselines on every
#      recording of the third (`eval --graphs/--cases` of the whole workspace, `--split all`; the held-out
#      location's rows of the per-location table are the result), and every fold's run beside the
#      all-locations run on the official test split (the cost of never seeing the location).
#
#   examples/forecast_experiments.sh [WS] [OUT]
#
#   WS    a workspace of all of interaction-full with graphs and cases already built (sgpred convert,
#         build-graphs, cases; examples/forecast_results.md, first section); read only. Default sgpred-work
#   OUT   where the experiments' workspaces go, default sgpred-forecast-exp: OUT/abl (the ablation runs;
#         a copy of WS/cases, so that nothing is written into WS), OUT/lolo/train-without-<X> (a workspace
#         of the two other locations: symlinked raw folders, convert, build-graphs, cases) and OUT/reports
#
# Environment (all optional):
#   EVERY=8        train on every K-th case of each training scene (1: all; forecast-every4 used 4)
#   EPOCHS=15      epochs (forecast-every4 used 30)
#   THREADS=1      threads per training run
#   SEED=0         the runs' seed
#   JOBS=2         training runs side by side (each under nice -n 10)
#   VARIANTS="none noedge lat,int lon,int lon,lat"   the ablation's variants besides the all-relations run
#                  (none: --relations none; noedge: --no-edge-data; a list: --relations LIST)
#   REPEAT_SEEDS=1 the all-relations run again with each of these seeds (fc-all-s<k>, its own paired row
#                  in the ablation table: the run-to-run variation the scene intervals do not hold); "" none
#   HELD_OUT="FT MA EP0"   the leave-one-location-out folds (FT: DR_USA_Roundabout_FT, MA:
#                  DR_USA_Intersection_MA, EP0: DR_USA_Intersection_EP0); "" skips the experiment
#   ABLATION=1     0 skips the ablation
#   DATA=../shared/data/interaction-full   the INTERACTION root (for the leave-one-location-out workspaces)
#   SGPRED=sgpred  the command to run (e.g. ".venv/bin/sgpred")
#
# The protocol is the same for every run of one table (EVERY, EPOCHS, THREADS, SEED), the all-relations
# reference included. Each command's wall time and the load (uptime) go to OUT/logs/<name>.log.
set -euo pipefail

WS=${1:-sgpred-work}
OUT=${2:-sgpred-forecast-exp}
EVERY=${EVERY:-8}
EPOCHS=${EPOCHS:-15}
THREADS=${THREADS:-1}
SEED=${SEED:-0}
JOBS=${JOBS:-2}
VARIANTS=${VARIANTS:-none noedge lat,int lon,int lon,lat}
REPEAT_SEEDS=${REPEAT_SEEDS-1}
HELD_OUT=${HELD_OUT-FT MA EP0}
ABLATION=${ABLATION:-1}
DATA=${DATA:-../shared/data/interaction-full}
SGPRED=${SGPRED:-sgpred}

for part in graphs cases; do
    if [ ! -f "$WS/$part/manifest.json" ]; then
        echo "error: $WS/$part: not built (run sgpred convert, build-graphs and cases there first)" >&2
        exit 1
    fi
done
WS=$(cd "$WS" && pwd)
mkdir -p "$OUT/logs" "$OUT/reports"
OUT=$(cd "$OUT" && pwd)
TRAIN=(train --model forecast --every "$EVERY" --epochs "$EPOCHS" --threads "$THREADS")

# One logged command: the command line, the start and end time, the wall time and the load.
logged() {
    local name=$1; shift
    local log="$OUT/logs/$name.log" start
    { echo "cmd: $SGPRED $*"; echo "start: $(date -u +%T) $(uptime)"; } > "$log"
    start=$(date +%s)
    local rc=0
    nice -n 10 $SGPRED "$@" >> "$log" 2>&1 || rc=$?
    echo "end: $(date -u +%T) rc=$rc wall=$(( $(date +%s) - start ))s $(uptime)" >> "$log"
    echo "$name: rc=$rc, $(( $(date +%s) - start )) s (log $log)"
    return "$rc"
}

# Run the queued "name|args" jobs, JOBS at a time.
run_queue() {
    local job
    for job in "$@"; do
        while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n || true; done
        # shellcheck disable=SC2086
        logged "${job%%|*}" ${job#*|} &
    done
    wait
}

location() {
    case $1 in
        FT) echo DR_USA_Roundabout_FT ;;
        MA) echo DR_USA_Intersection_MA ;;
        EP0) echo DR_USA_Intersection_EP0 ;;
        *) echo "error: held-out location $1: one of FT, MA, EP0" >&2; exit 2 ;;
    esac
}

if [ "$ABLATION" = 1 ]; then
    abl="$OUT/abl"
    mkdir -p "$abl"
    [ -d "$abl/cases" ] || cp -r "$WS/cases" "$abl/cases"
    queue=("abl-all|-w $abl ${TRAIN[*]} --seed $SEED --graphs $WS/graphs --name fc-all")
    runs=(fc-all)
    for v in $VARIANTS; do
        case $v in
            none) opt="--relations none" name=fc-none ;;
            noedge) opt="--no-edge-data" name=fc-noedge ;;
            *) opt="--relations $v" name="fc-rel-${v//,/-}" ;;
        esac
        queue+=("abl-${v//,/}|-w $abl ${TRAIN[*]} --seed $SEED --graphs $WS/graphs $opt --name $name")
        runs+=("$name")
    done
    for k in $REPEAT_SEEDS; do
        queue+=("abl-all-s$k|-w $abl ${TRAIN[*]} --seed $k --graphs $WS/graphs --name fc-all-s$k")
        runs+=("fc-all-s$k")
    done
    run_queue "${queue[@]}"
    # The markdown report, and (--json) the summary with every row's numbers in the log.
    logged abl-eval --json -w "$abl" eval "${runs[@]}" --graphs "$WS/graphs" --cases "$abl/cases" \
        --report forecast-markdown --out "$OUT/reports/ablation.md"
    cat "$OUT/reports/ablation.md"
fi

if [ -n "$HELD_OUT" ]; then
    [ -d "$OUT/abl/cases" ] || { mkdir -p "$OUT/abl"; cp -r "$WS/cases" "$OUT/abl/cases"; }
    TRACKS=$(cd "$DATA/recorded_trackfiles" && pwd)
    VAL_LIST=$(ls "$TRACKS"/validation-set-list*.txt | head -n 1)
    queue=()
    for x in $HELD_OUT; do
        held=$(location "$x")
        ws="$OUT/lolo/train-without-$x"
        mkdir -p "$ws/raw/recorded_trackfiles"
        for loc in DR_USA_Roundabout_FT DR_USA_Intersection_MA DR_USA_Intersection_EP0; do
            [ "$loc" = "$held" ] || ln -sfn "$TRACKS/$loc" "$ws/raw/recorded_trackfiles/$loc"
        done
        logged "build-$x-convert" -w "$ws" convert interaction "$ws/raw" --maps "$(dirname "$TRACKS")/maps" \
            --split "$VAL_LIST"
        logged "build-$x-build-graphs" -w "$ws" build-graphs
        logged "build-$x-cases" -w "$ws" cases
        queue+=("lolo-$x|-w $ws ${TRAIN[*]} --seed $SEED --name fc-without-$x")
    done
    run_queue "${queue[@]}"
    for x in $HELD_OUT; do
        ws="$OUT/lolo/train-without-$x"
        logged "lolo-$x-eval" --json -w "$ws" eval "fc-without-$x" --graphs "$WS/graphs" \
            --cases "$OUT/abl/cases" --split all --report forecast-markdown \
            --out "$OUT/reports/held-out-$x.md"
        echo "== held out $x: the rows of location $(location "$x") in $OUT/reports/held-out-$x.md"
    done
    # The cost of never seeing a location, on identical cases: every fold's run (and the all-locations
    # run fc-all of the ablation, when there is one) on the official test split of the whole workspace;
    # per location, a fold's run is held out there or in place (the other two: unseen recordings).
    gap=()
    [ -f "$OUT/abl/runs/fc-all/best.pt" ] && gap+=("$OUT/abl/runs/fc-all")
    for x in $HELD_OUT; do gap+=("$OUT/lolo/train-without-$x/runs/fc-without-$x"); done
    logged lolo-test-split-eval --json -w "$OUT/abl" eval "${gap[@]}" --graphs "$WS/graphs" \
        --cases "$OUT/abl/cases" --split test --report forecast-markdown --out "$OUT/reports/lolo-test-split.md"
fi

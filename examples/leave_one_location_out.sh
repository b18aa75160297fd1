#!/usr/bin/env bash
# Leave one location out on INTERACTION: train Single Step on two locations, score it on the third, for
# each of FT, MA and EP0 in turn; one combined Markdown table of the three folds.
#
#   examples/leave_one_location_out.sh [INTERACTION_ROOT] [WORKSPACE_ROOT]
#
#   INTERACTION_ROOT  recorded_trackfiles/<location>/ and maps/, default ../shared/data/interaction-full
#                     (read in place: the workspaces' raw folders are symlinks to its location folders)
#   WORKSPACE_ROOT    default sgpred-lolo: one workspace per location alone (the held-out data,
#                     loc-<X>/) and one per pair of the two others (train-without-<X>/), and
#                     reports/leave_one_location_out.md
#
# Environment (all optional):
#   EPOCHS=200    maximum epochs (the paper's protocol, early stop after 25 without improvement)
#   SEEDS="0"     one Single Step run per seed (runs single-seed<k>); the table gives mean +- std
#   EVERY=10      keep every K-th target frame (train and eval)
#   SPLIT_BY=     empty: sgpred's default split by scene; "time" for a handful of recordings (a smoke test
#                 on ../shared/data/interaction, whose pairs hold two recordings)
#   DEVICE=auto   auto | cpu | cuda
#   WORKERS=1     processes for convert / build-graphs
#   LOCATIONS="DR_USA_Roundabout_FT DR_USA_Intersection_MA DR_USA_Intersection_EP0"
#   SGPRED=sgpred the command to run (e.g. ".venv/bin/sgpred"); PYTHON=python3 (for the table; stdlib)
#
# Split: the training workspace's graphs carry the official validation list (convert --split), so each
# run's split is sgpred's official one: the listed recordings of the two training locations are its own
# test split (scored too, as the "in place" column: the same locations, unseen recordings), and early
# stopping uses a seeded share of the others. The held-out location is scored on all its recordings
# (eval --graphs, --split all: none of them was seen); its official validation recordings alone are
# `eval --graphs ... --split test`. Zero and Mean (train) are fit on each run's own training split,
# Mean on the held-out labels (it peeks, as the paper's).
set -euo pipefail

ROOT=${1:-../shared/data/interaction-full}
WSROOT=${2:-sgpred-lolo}
SGPRED=${SGPRED:-sgpred}
PYTHON=${PYTHON:-python3}
EPOCHS=${EPOCHS:-200}
SEEDS=${SEEDS:-0}
EVERY=${EVERY:-10}
DEVICE=${DEVICE:-auto}
WORKERS=${WORKERS:-1}
LOCATIONS=${LOCATIONS:-DR_USA_Roundabout_FT DR_USA_Intersection_MA DR_USA_Intersection_EP0}

TRACKS="$ROOT/recorded_trackfiles"
if [ ! -d "$TRACKS" ]; then
    echo "error: $ROOT: no recorded_trackfiles/ here (pass the INTERACTION root as the first argument)" >&2
    exit 1
fi
for loc in $LOCATIONS; do
    if [ ! -d "$TRACKS/$loc" ]; then echo "error: $TRACKS/$loc: no such location folder" >&2; exit 1; fi
done
ROOT=$(cd "$ROOT" && pwd)
TRACKS="$ROOT/recorded_trackfiles"
mkdir -p "$WSROOT/reports"
WSROOT=$(cd "$WSROOT" && pwd)
convert_opts=(--maps "$ROOT/maps")
VAL_LIST=$(ls "$TRACKS"/validation-set-list*.txt 2>/dev/null | head -n 1 || true)
if [ -n "$VAL_LIST" ]; then convert_opts+=(--split "$VAL_LIST"); fi
train_opts=(--model single --epochs "$EPOCHS" --every "$EVERY" --device "$DEVICE" --dataset interaction)
if [ -n "${SPLIT_BY:-}" ]; then train_opts+=(--split-by "$SPLIT_BY"); fi
if [ -n "${RESUME:-}" ]; then train_opts+=(--resume); fi

step() { printf '\n== %s (%s)\n' "$1" "$(date +%H:%M:%S)"; SECONDS=0; }
took() { printf '== %s took %d s\n' "$1" "$SECONDS"; }
short() { echo "${1##*_}"; }  # DR_USA_Roundabout_FT -> FT

# A workspace of the given locations: a raw folder of symlinks (never a copy), convert, build-graphs.
workspace() {
    local ws=$1; shift
    mkdir -p "$ws/raw/recorded_trackfiles"
    for loc in "$@"; do ln -sfn "$TRACKS/$loc" "$ws/raw/recorded_trackfiles/$loc"; done
    step "convert + build-graphs $(basename "$ws") ($*)"
    $SGPRED -w "$ws" -j "$WORKERS" convert interaction "$ws/raw" "${convert_opts[@]}"
    $SGPRED -w "$ws" -j "$WORKERS" build-graphs
    took "convert + build-graphs $(basename "$ws")"
}

for held in $LOCATIONS; do
    workspace "$WSROOT/loc-$(short "$held")" "$held"
done

for held in $LOCATIONS; do
    x=$(short "$held")
    others=()
    for loc in $LOCATIONS; do [ "$loc" = "$held" ] || others+=("$loc"); done
    ws="$WSROOT/train-without-$x"
    workspace "$ws" "${others[@]}"
    step "train Single Step without $x (seeds $SEEDS)"
    for s in $SEEDS; do
        $SGPRED -w "$ws" train --name "single-seed$s" --seed "$s" "${train_opts[@]}"
    done
    took "train Single Step without $x"
    step "eval on $x, and in place"
    runs=()
    for s in $SEEDS; do runs+=("single-seed$s"); done
    $SGPRED -w "$ws" eval "${runs[@]}" --graphs "$WSROOT/loc-$x/graphs" --split all \
        --report json --out "$WSROOT/reports/held-out-$x.json"
    $SGPRED -w "$ws" eval "${runs[@]}" --graphs "$WSROOT/loc-$x/graphs" --split all \
        --out "$WSROOT/reports/held-out-$x.txt"
    $SGPRED -w "$ws" eval "${runs[@]}" --report json --out "$WSROOT/reports/in-place-$x.json"
    took "eval on $x"
done

# One table: per held-out location, the model's row and the baselines refit on its training data.
"$PYTHON" - "$WSROOT/reports" $LOCATIONS > "$WSROOT/reports/leave_one_location_out.md" <<'EOF'
import json
import sys
from pathlib import Path

reports, locations = Path(sys.argv[1]), sys.argv[2:]


def cell(row, key):
    value, sd = row.get(key), row.get(f"{key}_std")
    if value is None:
        return ""
    return f"{value:.3f}" + (f" ± {sd:.3f}" if sd is not None else "")


def ci(row):
    lo, hi = row.get("l1_ci_lo"), row.get("l1_ci_hi")
    return "" if lo is None or hi is None else f"[{lo:.3f}, {hi:.3f}]"


print("| held out | trained on | tested on | L1 | L1 CI | MSE | FDE_3 | Zero L1 | Mean (train) L1 "
      "| Mean* L1 | in place L1 | seeds |")
print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
for location in locations:
    x = location.rsplit("_", 1)[-1]
    rows = [r for r in json.loads((reports / f"held-out-{x}.json").read_text())["rows"] if r["group"] == "all"]
    model = next(r for r in rows if r["model"].startswith("Single Step"))
    base = {r["model"].split(" [")[0]: r for r in rows if r is not model}
    own = json.loads((reports / f"in-place-{x}.json").read_text())["rows"]
    inplace = next((r for r in own if r["group"] == "all" and r["model"].startswith("Single Step")), {})
    seeds = len(model.get("seeds") or [0])
    print(f"| {x} | {model.get('trained_on', '')} | {model.get('tested_on', '')} | {cell(model, 'l1')} "
          f"| {ci(model)} | {cell(model, 'mse')} | {cell(model, 'fde3')} | {cell(base['Zero'], 'l1')} "
          f"| {cell(base['Mean (train)'], 'l1')} | {cell(base['Mean'], 'l1')} | {cell(inplace, 'l1')} "
          f"| {seeds} |")
print()
print("Single Step trained on the two other locations (official split there; in place: its own test split, "
      "the official validation recordings of those locations), scored on every recording of the held-out "
      "one. Zero and Mean (train) are fit on each run's own training split; Mean* on the held-out labels "
      "(it peeks). L1 CI: bootstrap over the held-out recordings.")
EOF
cat "$WSROOT/reports/leave_one_location_out.md"

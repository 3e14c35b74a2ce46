#!/usr/bin/env bash
# bench/gpu.sh: the CUDA path of salctl checked and measured in one short run on a GPU machine.
#
#     OUT=/path/to/results bash bench/gpu.sh                  # about 8 minutes at most
#     OUT=/tmp/r GPU_SH_QUICK=1 bash bench/gpu.sh             # every step shrunk to seconds
#
# In order, each step under its own time limit, a failed or cut step recorded and the next one
# run (steps.tsv: name, status, exit code, seconds, limit, files, command):
#
#   info            nvidia-smi (card, driver, memory) and the Python, torch, CUDA, Triton versions,
#                   the cores and the modules missing (bench/gpu_report.py info)
#   tests-eager     tests/test_cuda.py without torch.compile: a paper-size learner's exact resume,
#                   a Trainer run's checkpoint and resume, inline against parallel evaluation
#   tests-compiled  tests/test_cuda.py's compiled tests and tests/test_sac.py::test_runs_on_cuda
#                   (junit files and pytest logs)
#   update          bench/update.py --compile: paper-size updates/s, eager and compiled
#   loop-*          bench/loop.py --only paper --device cuda, one run per collector (inline,
#                   parallel, decoupled) on all twenty tasks with one worker per usable core,
#                   each sized to about a minute: transitions/s and the per-phase breakdown
#   dry-run         salctl train --config paper --device cuda --dry-run --json: the projected
#                   wall time of the paper run, calibrated on this machine
#   envrate         one core's env steps/s over the twenty tasks (bench/gpu_report.py envrate),
#                   so the summary sets the projection beside the simulation bound
#   summary         summary.json and summary.md: every step, every figure with its source file
#                   and command, and the comparisons (bench/gpu_report.py summary)
#
# Without CUDA every step that needs it is recorded as "skipped: no CUDA"; the dry run then
# calibrates on the CPU. Settings (environment):
#
#   OUT                 the results folder (required; created)
#   GPU_SH_QUICK=1      every step shrunk to seconds (two tasks, tiny networks in the dry run)
#   GPU_SH_BUDGET_S     the steps' seconds (default 455, quick 240); later steps get what
#                       is left when an earlier one runs long
#   GPU_SH_PACK=1       at the end, every file but summary.* and gpu.log packed into results.tar.gz
#   GPU_SH_WHEELS=DIR   wheels to install first (pip --target, no index), for a machine that lacks
#                       the simulators
#   PYTHON              the interpreter (default .venv/bin/python where it imports torch, else
#                       python3)
#   GPU_SH_DEVICE=cpu   run the CUDA steps on the CPU instead (a check of this script's plumbing
#                       on a machine without a GPU; the CUDA tests then skip themselves)
set -euo pipefail

OUT=${OUT:?set OUT to the folder the results go to}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO"

QUICK=${GPU_SH_QUICK:-0}
# Each step's reserve: the seconds kept for the steps after it (full run, quick run).
if [[ $QUICK == 1 ]]; then
    BUDGET=${GPU_SH_BUDGET_S:-240}
    R_TESTS=150 R_COMPILED=130 R_UPDATE=120 LOOP_TAIL=50 R_DRY=15
else
    BUDGET=${GPU_SH_BUDGET_S:-455}
    R_TESTS=330 R_COMPILED=260 R_UPDATE=230 LOOP_TAIL=70 R_DRY=25
fi
PACK=${GPU_SH_PACK:-0}
START=$(date +%s.%N)
STEPS="$OUT/steps.tsv"
: > "$STEPS"
: > "$OUT/gpu.log"

elapsed() { awk -v a="$START" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }
log() { printf '[gpu.sh %6ss] %s\n' "$(elapsed)" "$*" | tee -a "$OUT/gpu.log" >&2; }

if [[ -n ${PYTHON:-} ]]; then
    PY=$PYTHON
elif [[ -x .venv/bin/python ]] && .venv/bin/python -c 'import torch' 2>/dev/null; then
    PY=.venv/bin/python
else
    PY=$(command -v python3 || command -v python)
fi
export PYTHONPATH="$REPO${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1
# Compiled kernels and autotuning results shared by every step's process: the first compile
# pays, the later ones load.
export TORCHINDUCTOR_CACHE_DIR=${TORCHINDUCTOR_CACHE_DIR:-${TMPDIR:-/tmp}/gpu-sh-inductor}
CACHE_WARM=no
if [[ -d $TORCHINDUCTOR_CACHE_DIR ]]; then CACHE_WARM=yes; fi

# One row of steps.tsv: name, status, exit code, seconds, limit, files, command.
record() { printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$@" >> "$STEPS"; }

# The limit of a step: its cap, or what the budget leaves once the later steps' reserve is kept.
limit_for() {
    local cap=$1 reserve=$2 left
    left=$(awk -v b="$BUDGET" -v e="$(elapsed)" -v r="$reserve" 'BEGIN { printf "%d", b - e - r }')
    if (( left < cap )); then echo "$left"; else echo "$cap"; fi
}

# run_step NAME CAP RESERVE STDOUT FILES -- COMMAND...: COMMAND under `timeout`, its stdout in
# OUT/STDOUT (OUT/NAME.log: stdout and stderr together), its stderr in OUT/NAME.log.
run_step() {
    local name=$1 cap=$2 reserve=$3 stdout=$4 files=$5
    shift 5
    if [[ ${1:-} == -- ]]; then shift; fi
    local cmd limit rc=0 t0 secs status=ok
    cmd=$(printf '%q ' "$@")
    cmd=${cmd% }
    limit=$(limit_for "$cap" "$reserve")
    if (( limit < 10 )); then
        log "$name: skipped, out of time"
        record "$name" "skipped: out of time" "" 0 "$limit" "" "$cmd"
        return 0
    fi
    log "$name (limit ${limit} s): $cmd"
    t0=$(date +%s.%N)
    if [[ $stdout == "$name.log" ]]; then
        if timeout -k 5 "$limit" "$@" > "$OUT/$stdout" 2>&1; then
            rc=0
        else
            rc=$?
        fi
    else
        if timeout -k 5 "$limit" "$@" > "$OUT/$stdout" 2> "$OUT/$name.log"; then
            rc=0
        else
            rc=$?
        fi
    fi
    secs=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
    if (( rc == 124 || rc == 137 )); then
        status="timeout"
    elif (( rc != 0 )); then
        status="failed"
    fi
    log "$name: $status (exit $rc) in $secs s"
    if [[ $status != ok ]]; then
        tail -n 5 "$OUT/$name.log" 2>/dev/null | sed 's/^/    /' >&2 || true
    fi
    record "$name" "$status" "$rc" "$secs" "$limit" "$files" "$cmd"
}

skip() { log "$1: $2"; record "$1" "$2" "" 0 "" "" "$3"; }

# ---------------------------------------------------------------- the simulators' wheels
if [[ -n ${GPU_SH_WHEELS:-} ]]; then
    SITE=${TMPDIR:-/tmp}/gpu-sh-site
    run_step wheels 120 400 wheels.log "" -- \
        "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
        --target "$SITE" $(ls "$GPU_SH_WHEELS"/*.whl)
    export PYTHONPATH="$SITE:$PYTHONPATH"
fi

# salctl run from its folder, not installed: its alignment files are the package
# salctl._alignments only once installed (pyproject.toml), so a copy of the package with them,
# first on the path. (`python -P -m ...` below: -m would put this folder, and its salctl, first.)
if ! "$PY" -c 'import salctl._alignments' 2>/dev/null; then
    SRC=${TMPDIR:-/tmp}/gpu-sh-src
    rm -rf "$SRC" && mkdir -p "$SRC"
    cp -r salctl "$SRC/salctl"
    cp -r alignments "$SRC/salctl/_alignments"
    touch "$SRC/salctl/_alignments/__init__.py"
    export PYTHONPATH="$SRC:$PYTHONPATH"
    log "salctl is not installed for $PY: running a copy of salctl/ with its alignments ($SRC)"
fi

# ---------------------------------------------------------------- info
t0=$(date +%s.%N)
smi=no
if command -v nvidia-smi > /dev/null; then
    smi=yes
    timeout 20 nvidia-smi --query-gpu=name,driver_version,memory.total,compute_cap \
        --format=csv,noheader > "$OUT/info-nvidia-smi.csv" 2>> "$OUT/info.log" || true
    timeout 20 nvidia-smi > "$OUT/info-nvidia-smi.txt" 2>> "$OUT/info.log" || true
fi
rc=0
timeout 60 "$PY" bench/gpu_report.py info > "$OUT/info-python.json" 2>> "$OUT/info.log" || rc=$?
{
    echo "python: $PY"
    echo "inductor cache: $TORCHINDUCTOR_CACHE_DIR (existed at start: $CACHE_WARM)"
    echo "git commit: $(git rev-parse HEAD 2>/dev/null || echo unknown)"
    echo "nvidia-smi: $smi"
} >> "$OUT/info.log"
secs=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
files=info-python.json,info.log
if [[ $smi == yes ]]; then files=info-nvidia-smi.csv,info-nvidia-smi.txt,$files; fi
if (( rc == 0 )); then status=ok; else status=failed; fi
record info "$status" "$rc" "$secs" 60 "$files" "nvidia-smi; $PY bench/gpu_report.py info"
log "info: $status; nvidia-smi $smi; $(head -c 200 "$OUT/info-nvidia-smi.csv" 2>/dev/null || true)"

# From the info step: CUDA (0 or 1), the usable cores, the modules missing.
CUDA=0 CORES=$(nproc) MISSING=""
if facts=$("$PY" -c 'import json, sys
d = json.load(open(sys.argv[1]))
print(int(bool(d.get("cuda_available"))), d.get("cpu_affinity") or d.get("cpu_count") or 1,
      " ".join(d.get("missing", [])))' "$OUT/info-python.json" 2>> "$OUT/info.log"); then
    read -r CUDA CORES MISSING <<< "$facts"
fi
SIMS_MISSING=""
for m in gymnasium mujoco metaworld gymnasium_robotics sqlalchemy; do
    if [[ " $MISSING " == *" $m "* ]]; then SIMS_MISSING="$SIMS_MISSING $m"; fi
done
DEV=cuda
if [[ ${GPU_SH_DEVICE:-cuda} == cpu ]]; then DEV=cpu CUDA=1; fi
log "CUDA $CUDA (device $DEV); $CORES usable cores; modules missing:${MISSING:+ }${MISSING:-none}"

TIMEOUT_OPT=()
if "$PY" -c 'import pytest_timeout' 2>/dev/null; then TIMEOUT_OPT=(--timeout 150); fi
PYTEST=("$PY" -P -m pytest -v -rA -p no:cacheprovider -o junit_family=xunit1
        ${TIMEOUT_OPT[@]+"${TIMEOUT_OPT[@]}"})

# ---------------------------------------------------------------- the CUDA tests
if (( CUDA )); then
    run_step tests-eager 90 "$R_TESTS" tests-eager.log tests-eager.xml,tests-eager.log -- \
        "${PYTEST[@]}" --junitxml="$OUT/tests-eager.xml" tests/test_cuda.py -k "not compiled"
    if [[ $QUICK == 1 ]]; then
        skip tests-compiled "skipped: quick mode (a cold compile takes minutes)" \
            "pytest tests/test_cuda.py tests/test_sac.py::test_runs_on_cuda -k compiled"
    else
        run_step tests-compiled 170 "$R_COMPILED" tests-compiled.log \
            tests-compiled.xml,tests-compiled.log -- \
            "${PYTEST[@]}" --junitxml="$OUT/tests-compiled.xml" tests/test_cuda.py \
            tests/test_sac.py::test_runs_on_cuda -k "compiled or test_runs_on_cuda"
    fi
else
    skip tests-eager "skipped: no CUDA" "pytest tests/test_cuda.py -k 'not compiled'"
    skip tests-compiled "skipped: no CUDA" \
        "pytest tests/test_cuda.py tests/test_sac.py::test_runs_on_cuda -k compiled"
fi

# ---------------------------------------------------------------- updates/s at the paper's size
if [[ $QUICK == 1 ]]; then UPD=(--updates 2 --rounds 1); else UPD=(--updates 50 --rounds 3); fi
if (( CUDA )); then
    run_step update 75 "$R_UPDATE" update.json update.json,update.log -- \
        "$PY" bench/update.py --compile --device "$DEV" "${UPD[@]}" --json
else
    skip update "skipped: no CUDA" "bench/update.py --compile --device cuda ${UPD[*]} --json"
fi

# ---------------------------------------------------------------- the paper loop, each collector
EPISODE=${GPU_SH_EPISODE_STEPS:-100}
if [[ $QUICK == 1 ]]; then
    LOOP_ARGS=(--tasks mw/reach-v3,fk/microwave --paper-episode-steps 5 --epochs 1 --workers 2)
else
    LOOP_ARGS=(--paper-episode-steps "$EPISODE" --epochs 2 --workers "$CORES")
fi
update_json=""
if [[ -s $OUT/update.json ]]; then update_json=$OUT/update.json; fi
collectors=(inline parallel decoupled)
for i in "${!collectors[@]}"; do
    c=${collectors[$i]}
    base=(bench/loop.py --only paper --device "$DEV" --collector "$c")
    if (( ! CUDA )); then
        skip "loop-$c" "skipped: no CUDA" "${base[*]} ${LOOP_ARGS[*]} --json"
        continue
    fi
    if [[ -n $SIMS_MISSING ]]; then
        skip "loop-$c" "skipped: missing python modules:$SIMS_MISSING" "${base[*]} --json"
        continue
    fi
    rows_left=$(( ${#collectors[@]} - i ))
    share=$(awk -v b="$BUDGET" -v e="$(elapsed)" -v r="$LOOP_TAIL" -v n="$rows_left" \
        'BEGIN { s = (b - e - r) / n; if (s > 75) s = 75; printf "%d", s }')
    if [[ $QUICK == 1 ]]; then
        steps=8
    else
        steps=$("$PY" bench/gpu_report.py loop-steps --timeout "$share" --epochs 2 \
            --episode-steps "$EPISODE" --workers "$CORES" --out "$OUT/loop-$c-sizing.json" \
            ${update_json:+--update "$update_json"} 2>> "$OUT/gpu.log" |
            awk -v c="$c" '$1 == c { print $2 }')
        steps=${steps:-200}
    fi
    rest=$(( LOOP_TAIL + (rows_left - 1) * 20 ))
    files=loop-$c.json,loop-$c.log
    if [[ -s $OUT/loop-$c-sizing.json ]]; then files=$files,loop-$c-sizing.json; fi
    run_step "loop-$c" "$share" "$rest" "loop-$c.json" "$files" -- \
        "$PY" "${base[@]}" --paper-steps "$steps" "${LOOP_ARGS[@]}" --json
done

# ---------------------------------------------------------------- the dry run's projection
DRY=(-P -m salctl train --config paper --dry-run --json)
if [[ $QUICK == 1 ]]; then
    cat > "$OUT/quick-config.yaml" <<'YAML'
# bench/gpu.sh quick mode: the paper preset's schedule on two tasks with tiny networks
preset: paper
tasks: [mw/reach-v3, fk/microwave]
net: {translation_hidden: [32], latent_dim: 32, trunk_hidden: [32], head_hidden: [32],
      critic_hidden: [32]}
sac: {batch_size: 64}
YAML
    DRY=(-P -m salctl train --config "$OUT/quick-config.yaml" --dry-run --json)
fi
if (( CUDA )); then DEVICE=$DEV; else DEVICE=cpu; fi
if [[ -n $SIMS_MISSING ]]; then
    skip dry-run "skipped: missing python modules:$SIMS_MISSING" "python ${DRY[*]} --device $DEVICE"
else
    run_step dry-run 60 "$R_DRY" dry-run.json dry-run.json,dry-run.log -- \
        "$PY" "${DRY[@]}" --device "$DEVICE"
fi

# ---------------------------------------------------------------- the simulation bound
if [[ $QUICK == 1 ]]; then
    ENV=(--per-domain 1 --steps 20)
else
    ENV=(--steps 100)
fi
if [[ -n $SIMS_MISSING ]]; then
    skip envrate "skipped: missing python modules:$SIMS_MISSING" "bench/gpu_report.py envrate"
else
    run_step envrate 30 5 envrate.json envrate.json,envrate.log -- \
        "$PY" bench/gpu_report.py envrate "${ENV[@]}"
fi

# ---------------------------------------------------------------- the summary
SUMMARY=(bench/gpu_report.py summary "$OUT" --budget "$BUDGET" --elapsed "$(elapsed)")
if [[ $QUICK == 1 ]]; then SUMMARY+=(--quick); fi
if ! timeout 60 "$PY" "${SUMMARY[@]}" >> "$OUT/gpu.log" 2>&1; then
    log "summary: bench/gpu_report.py failed; summary.md lists the steps alone"
    { echo "# bench/gpu.sh summary (bench/gpu_report.py failed: see gpu.log)"; echo
      echo '```'; cat "$STEPS"; echo '```'; } > "$OUT/summary.md"
    "$PY" -c 'import json, sys
rows = [dict(zip(("name", "status", "rc", "seconds", "limit_s", "files", "command"),
                 line.rstrip("\n").split("\t"))) for line in open(sys.argv[1]) if line.strip()]
json.dump({"steps": rows, "figures": [], "error": "bench/gpu_report.py summary failed"},
          open(sys.argv[2], "w"), indent=2)' "$STEPS" "$OUT/summary.json" || true
fi
log "done in $(elapsed) s; $OUT/summary.md"

if [[ $PACK == 1 ]]; then
    (cd "$OUT" && tar czf results.tar.gz --exclude=results.tar.gz --exclude=summary.json \
        --exclude=summary.md --exclude=gpu.log -- * && \
        find . -mindepth 1 -maxdepth 1 ! -name results.tar.gz ! -name summary.json \
            ! -name summary.md ! -name gpu.log -exec rm -rf {} +)
fi
cat "$OUT/summary.md"

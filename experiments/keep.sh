# Sourced by the long-run scripts (run_160k.sh, nav_runs.sh): a run's outputs/ directory ends with a session's
# checkout, so its config, metrics and latest checkpoint are copied to a folder in git every minute, and a later
# checkout restores the run from that copy (commit it when a session stops with the run unfinished).
#   restore_run RUN KEEP   # a new checkout: put KEEP's checkpoint, config and metrics back into RUN
#   start_copier RUN KEEP  # copy RUN's files to KEEP now and every minute until the script exits, and once more then
restore_run() {
  local run=$1 keep=$2
  if [ ! -f "$run/checkpoints/latest.pt" ] && [ -f "$keep/checkpoint/latest.pt" ]; then
    mkdir -p "$run/checkpoints"
    cp "$keep/checkpoint/latest.pt" "$run/checkpoints/latest.pt"
    cp "$keep/config.yaml" "$keep/metrics.jsonl" "$run/"
    echo "restored $(date -u +%FT%TZ) from $keep/checkpoint/latest.pt" >> "$keep/legs.txt"
  fi
}
keep_copies() {
  local run=$1 keep=$2
  cp "$run/config.yaml" "$run/metrics.jsonl" "$keep/" 2>/dev/null || true
  local src=$run/checkpoints/latest.pt dst=$keep/checkpoint/latest.pt
  if [ -f "$src" ] && [ "$src" -nt "$dst" ]; then  # whole or not at all: copy beside, then rename
    mkdir -p "$keep/checkpoint" && cp "$src" "$dst.tmp" && mv "$dst.tmp" "$dst" || true
  fi
}
start_copier() {
  local run=$1 keep=$2
  ( while sleep 60; do keep_copies "$run" "$keep"; done ) &
  COPIER=$!
  # shellcheck disable=SC2064
  trap "kill $COPIER; keep_copies '$run' '$keep'" EXIT
}

#!/bin/bash
# A run longer than one device call (issue 18: taylor_green_3d at 128^3 with sph_ale), as restartable chunks.
#   bash bench/chunked_run.sh SECONDS STEPS CKDIR CSV -- python docs/taylor_green_3d.py run --n 128 ... [--t-end T]
# Each chunk is the given command with --set max_steps=STEPS, restarting from the newest checkpoint in CKDIR (the
# run loop's restart is bit-identical: docs/architecture.md) and checkpointing every STEPS/4 steps into the other
# of CKDIR/a.h5, CKDIR/b.h5; CKDIR/last names the newest. Chunks follow each other until the run reaches its t_end
# (read from CSV's header) or SECONDS have passed; the last chunk is stopped with SIGINT 20 s before the deadline,
# which writes a final checkpoint, so a later call with the same CKDIR (the machine still warm) loses nothing.
# After each chunk CSV (the whole E(t) history so far: the diagnostics travel in the checkpoint) goes to $OUT.
set -u
BUDGET=$1; STEPS=$2; CK=$3; CSV=$4; shift 4
[ "${1:-}" = "--" ] && shift
mkdir -p "$CK" "${OUT:-/tmp/out}"
END=$((SECONDS + BUDGET))
T_END=10
for ((i = 1; i < $#; i++)); do [ "${!i}" = "--t-end" ] && { j=$((i + 1)); T_END=${!j}; }; done
done_yet() {
  python - "$CSV" "$T_END" <<'EOF'
import json, sys
try:
    rec = json.loads(open(sys.argv[1]).readline()[2:])
except (OSError, ValueError):
    sys.exit(1)
sys.exit(0 if rec.get("t", 0) >= float(sys.argv[2]) * (1 - 1e-9) or rec.get("status") != "ok" else 1)
EOF
}
while :; do
  LEFT=$((END - SECONDS - 20))
  [ "$LEFT" -lt 40 ] && { echo "chunked_run: $((END - SECONDS)) s left, stopping"; break; }
  LAST=$(cat "$CK/last" 2>/dev/null || true)
  NEXT=a; [ "$LAST" = a ] && NEXT=b
  RESTART=(); [ -n "$LAST" ] && RESTART=(--set "restart=$CK/$LAST.h5")
  rm -f "$CK/$NEXT.h5"  # older than LAST: never restart from it
  T0=$SECONDS
  timeout -s INT "$LEFT" "$@" "${RESTART[@]}" --set "checkpoint=$CK/$NEXT.h5" \
    --set "checkpoint_every=$((STEPS / 4 > 0 ? STEPS / 4 : 1))" --set "max_steps=$STEPS"
  RC=$?
  [ -f "$CK/$NEXT.h5" ] && echo "$NEXT" > "$CK/last"
  echo "chunked_run: chunk exit $RC after $((SECONDS - T0)) s, newest checkpoint $(cat "$CK/last" 2>/dev/null)"
  cp "$CSV" "${OUT:-/tmp/out}/" 2>/dev/null
  [ "$RC" -ne 0 ] && break
  done_yet && { echo "chunked_run: t_end reached"; break; }
done

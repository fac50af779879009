#!/usr/bin/env bash
# The measurements of docs/live.md and the README's latency table (SPEC §17): the bundled walk
# replayed at 1× by the QTM test double, run live at 500 Hz, into the RTDE test double, which
# judges every command; then bench --live (mapping + limiter per cycle, no network).
# Usage: docs/live-table.sh [RESULTS_DIR]   (default: the demo's executable mapping)
set -euo pipefail
cd "$(dirname "$0")/.."
B=target/release/mocap-retarget
cargo build --release --quiet
W=${1:-results/demo-executable}
if [ ! -f "$W/best.json" ]; then
  echo "no $W/best.json: run 'cargo run --release -- demo' first, or pass a results folder" >&2
  exit 2
fi
TMP=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$TMP"' EXIT
$B fake-qtm data/HDM_mm_01-02_03_120.c3d --port 42223 &
$B fake-rtde --robot "$W" --port 42004 --script-port 42002 --report "$TMP/rtde.json" &
sleep 0.5
$B live --weights "$W" --source qtm:127.0.0.1:42223 --sink rtde:127.0.0.1:42004/42002 \
  --rate 500 --report "$TMP/live.json" --quiet
wait %2
python3 - "$TMP/live.json" "$TMP/rtde.json" <<'PY'
import json, sys
live, rtde = (json.load(open(p)) for p in sys.argv[1:3])
s = rtde["sessions"][0]
print(f"frames {live['frames_received']} received, {live['frames_used']} used, "
      f"{live['frames_skipped']} skipped, {live['frames_missed']} missed by the source; "
      f"cycles {live['cycles']}, late {live['late_cycles']}")
for k in ("added_latency", "latency_to_send", "send_jitter", "compute"):
    v = live[k]
    print(f"{k:16} p50 {v['p50_ms']:.3f} ms  p99 {v['p99_ms']:.3f} ms  max {v['max_ms']:.3f} ms")
print(f"controller: {s['commands']} commands, {s['counter_gaps']} gaps, within limits "
      f"{all(v == 0 for v in s['counts'].values())}, vel {s['max_vel_ratio']:.3f} "
      f"acc {s['max_acc_ratio']:.3f} jerk {s['max_jerk_ratio']:.3f} of the limits")
PY
$B bench --live "$W" --rate 500 --reps 3

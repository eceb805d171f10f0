#!/usr/bin/env bash
# The command path first, measured: the demo (CONFIG, config/demo.toml) for FRAMES frames, alone; with
# the monitor on and one headless Chromium page watching its MJPEG stream, under the shipped
# [priority] (the monitor idle, the work that can wait at nice 10); and the same with every
# process at nice 0 (no priorities); and with the command path under SCHED_FIFO
# (priority.command_path_fifo = 10). Writes the share of frames within budget and capture to
# command p99 of each run as JSON to OUT (default bench-command-path.json).
#   bench/scripts/command-path-first.sh [FRAMES] [OUT] [CONFIG]   (CONFIG: config/demo.toml)
set -euo pipefail
cd "$(dirname "$0")/../.."
frames=${1:-400}
out=${2:-bench-command-path.json}
base=${3:-config/demo.toml}
bin=target/release/pitchcam
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
port=$((20000 + RANDOM % 20000))

run() { # NAME CONFIG MONITOR(0|1)
    local name=$1 config=$2 monitor=$3 args=()
    if [ "$monitor" = 1 ]; then args=(--monitor "127.0.0.1:$port"); fi
    "$bin" run --config "$config" --frames "$frames" --report "$work/$name.json" "${args[@]}" \
        > /dev/null 2> "$work/$name.log" &
    local run_pid=$!
    if [ "$monitor" = 1 ]; then
        for _ in $(seq 100); do
            curl -s -o /dev/null "http://127.0.0.1:$port/" && break
            sleep 0.1
        done
        chromium --headless --no-sandbox --disable-gpu --user-data-dir="$work/chromium-$name" \
            "http://127.0.0.1:$port/" > /dev/null 2>&1 &
        local browser=$!
    fi
    wait "$run_pid"
    if [ "$monitor" = 1 ]; then kill "$browser" 2>/dev/null || true; wait "$browser" 2>/dev/null || true; fi
}

# CONFIG with its [priority] table (if any) replaced by PRIORITY's lines: a second [priority]
# table would be refused as a duplicate.
with_priority() { # OUT PRIORITY
    python3 - "$base" "$1" "$2" <<'PY'
import re, sys
base, out, priority = sys.argv[1:]
lines, skipping = [], False
for line in open(base):
    if re.match(r"\s*\[", line):
        skipping = re.match(r"\s*\[priority\]\s*(#.*)?$", line) is not None
    if not skipping:
        lines.append(line)
open(out, "w").write("".join(lines) + "\n[priority]\n" + priority + "\n")
PY
}

flat="$work/flat.toml"
with_priority "$flat" $'command_path_nice = 0\nbackground_nice = 0\nmonitor_idle = false'

fifo="$work/fifo.toml"
with_priority "$fifo" 'command_path_fifo = 10'

run alone "$base" 0
run watched "$base" 1
run watched_flat "$flat" 1
run watched_fifo "$fifo" 1

python3 - "$work" "$out" "$frames" "$base" <<'PY'
import json, sys
work, out, frames, base = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
result = {"config": base, "frames": frames, "runs": {}}
for name in ["alone", "watched", "watched_flat", "watched_fifo"]:
    r = json.load(open(f"{work}/{name}.json"))
    result["runs"][name] = {
        "within_budget_share": r["frames"]["within_budget_share"],
        "capture_to_command_us": {k: r["latency_us"]["capture_to_command"][k] for k in ("p50", "p99", "max")},
        "monitor_drawn": r["frames"]["monitor_drawn"],
        "scheduling": {p["name"]: p["scheduling"] for p in r["processes"]},
    }
json.dump(result, open(out, "w"), indent=2)
print(json.dumps(result, indent=2))
PY

#!/usr/bin/env bash
# Soak test: runs the release daemon on the built-in demo (every sensor
# simulated, the whole pipeline, the hub and the feed, one watching client)
# and prints its resident memory and CPU every INTERVAL seconds.
#
#   scripts/soak.sh [DURATION_S=3600] [INTERVAL_S=30]
#
# Loopback only; the daemon and the client are stopped at the end (or on
# Ctrl-C). Its state (the hazard log) goes to a temporary directory.
set -euo pipefail
cd "$(dirname "$0")/.."
duration=${1:-3600}
interval=${2:-30}
cargo build --release --quiet --bins
state=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
sed -e "s|^state_dir = .*|state_dir = \"$state/state\"|" \
    -e "s|^scenario = \"|scenario = \"$PWD/config/|" \
    -e "s|^bind = \"127.0.0.1:7700\"|bind = \"127.0.0.1:$port\"|" \
    config/demo.toml > "$state/demo.toml"
RUST_LOG=warn NO_COLOR=1 target/release/hazardd run --config "$state/demo.toml" 2> "$state/daemon.log" &
pid=$!
sleep 1
target/release/hazardctl --addr "127.0.0.1:$port" history --json > /dev/null 2>&1 || true
target/release/hazardctl --addr "127.0.0.1:$port" watch > /dev/null 2>&1 &
watcher=$!
cleanup() { kill "$watcher" "$pid" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$state"; }
trap cleanup EXIT
hz=$(getconf CLK_TCK)
ticks() { awk '{print $14 + $15}' "/proc/$pid/stat"; }
printf '%8s %10s %8s %12s\n' elapsed_s rss_kB cpu_% log_bytes
start=$(date +%s)
last_t=$start
last_c=$(ticks)
while :; do
  sleep "$interval"
  kill -0 "$pid" 2>/dev/null || { echo "hazardd exited; its log:"; cat "$state/daemon.log"; exit 1; }
  now=$(date +%s)
  c=$(ticks)
  rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$pid/status")
  cpu=$(awk -v dc=$((c - last_c)) -v dt=$((now - last_t)) -v hz="$hz" 'BEGIN {printf "%.1f", 100 * dc / hz / (dt > 0 ? dt : 1)}')
  logb=$(cat "$state"/state/hazards*.jsonl 2>/dev/null | wc -c)
  printf '%8d %10d %8s %12d\n' $((now - start)) "$rss" "$cpu" "$logb"
  last_t=$now
  last_c=$c
  [ $((now - start)) -ge "$duration" ] && break
done

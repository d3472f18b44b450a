#!/usr/bin/env bash
# Reliability probe: the hostile-input and failure cases of the reliability
# campaign, end to end against the release binary, on loopback only and
# bounded in time (about a minute). Each case prints PASS or FAIL; the exit
# status is the number of failures.
#
#   scripts/probe.sh            # every case; the disk-full case needs root
#
# 1. garbage on the LiDAR's data and position ports keeps sensor_lost raised
#    and raises nothing else (no high_ambient_temperature from forged boards)
# 2. a second daemon on the same state_dir exits, naming the first one's pid
# 3. bad feed input: invalid UTF-8, since_seq at u64::MAX, a malformed line
#    before auth, a guessed token (rate-limited)
# 4. disk full (a 2 MB tmpfs): the feed stays live, disk_full is raised and
#    cleared, and afterwards every event is in the log, one per line
set -uo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet --bins || exit 1
bin=$PWD/target/release
work=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done
  wait 2>/dev/null
  mountpoint -q "$work/state" 2>/dev/null && umount -l "$work/state"
  rm -rf "$work"
}
trap cleanup EXIT
fails=0
pass() { echo "PASS  $1"; }
fail() { echo "FAIL  $1: $2"; fails=$((fails + 1)); }
free_port() { python3 -c 'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

feed=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
dp=$(free_port)
pp=$(free_port)
token=probe-token-0123
mkdir -p "$work/thermal/thermal_zone0" "$work/state"
echo 45000 > "$work/thermal/thermal_zone0/temp"
wifi() {
  printf 'Inter-| sta-|   Quality        |   Discarded packets               | Missed | WE\n face | tus | link level noise |  nwid  crypt   frag  retry   misc | beacon | 22\n  wlan0: 0000   40.  %s.  -256        0      0      0      0      0        0\n' "$1" > "$work/wireless.tmp"
  mv "$work/wireless.tmp" "$work/wireless"
}
wifi -50
cat > "$work/hazardd.toml" <<EOF
[robot]
name = "probe"
[daemon]
state_dir = "$work/state"
health_period_ms = 200
[feed]
bind = "127.0.0.1:$feed"
auth_token = "$token"
max_auth_failures_per_minute = 3
[tracker]
clear_after_ms = 1500
update_interval_ms = 0
[monitors.internal]
period_ms = 200
thermal_dir = "$work/thermal"
min_free_disk_mib = 0.0
[monitors.wifi]
interface = "wlan0"
path = "$work/wireless"
period_ms = 200
[monitors.ambient]
warning_c = 60.0
critical_c = 80.0
[lidar]
enabled = true
bind = "127.0.0.1"
data_port = $dp
position_port = $pp
timeout_ms = 500
EOF
disk_case=0
if [ "$(id -u)" = 0 ] && mount -t tmpfs -o size=2m tmpfs "$work/state" 2>/dev/null; then
  disk_case=1
fi
RUST_LOG=info NO_COLOR=1 "$bin/hazardd" run --config "$work/hazardd.toml" 2> "$work/daemon.log" &
pid=$!
pids+=("$pid")
for _ in $(seq 50); do grep -q "feed listening" "$work/daemon.log" && break; sleep 0.1; done
ctl() { "$bin/hazardctl" --addr "127.0.0.1:$feed" --token "$token" --timeout-s 5 "$@"; }

# 1. Garbage on both LiDAR ports for 4 s.
python3 - "$dp" "$pp" <<'EOF'
import os, random, socket, sys, time
dp, pp = int(sys.argv[1]), int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
end = time.time() + 4
while time.time() < end:
    s.sendto(os.urandom(100), ("127.0.0.1", dp))
    s.sendto(os.urandom(1206), ("127.0.0.1", dp))
    s.sendto(os.urandom(random.randint(1, 1205)), ("127.0.0.1", dp))
    pos = bytearray(os.urandom(512))
    pos[187] = random.randint(206, 246)
    s.sendto(bytes(pos), ("127.0.0.1", pp))
    time.sleep(0.002)
EOF
active=$(ctl --json active 2>&1)
kinds=$(printf '%s\n' "$active" | python3 -c '
import json, sys
for l in sys.stdin:
    try: m = json.loads(l)
    except ValueError: continue
    if m.get("type") == "hazard":
        h = m["hazard"]; print(h["kind"] + ":" + str(h["details"].get("key")))' | sort -u | tr '\n' ' ')
health=$(ctl --json health 2>&1)
if [ "$kinds" = "sensor_lost:lidar " ] && printf '%s' "$health" | grep -q 'invalid items'; then
  pass "garbage on the LiDAR ports: only sensor_lost(lidar), health names the invalid data"
else
  fail "garbage on the LiDAR ports" "active: $kinds"
fi

# 2. A second daemon on the same state_dir.
out=$(timeout 10 "$bin/hazardd" run --config "$work/hazardd.toml" --feed-addr 127.0.0.1:0 2>&1)
rc=$?
if [ $rc -ne 0 ] && printf '%s' "$out" | grep -q "pid $pid"; then
  pass "second daemon refused, naming pid $pid"
else
  fail "second daemon" "rc=$rc: $(printf '%s' "$out" | tail -1)"
fi

# 3. Bad feed input.
python3 - "$feed" "$token" <<'EOF' && pass "bad feed input: UTF-8, since_seq max, pre-auth garbage, guessed tokens" || fail "bad feed input" "see above"
import json, socket, sys
port, token = int(sys.argv[1]), sys.argv[2]
def session(lines, src="127.0.0.1"):
    s = socket.create_connection(("127.0.0.1", port), timeout=5, source_address=(src, 0))
    for l in lines:
        s.sendall(l)
    data = b""
    try:
        while True:
            b = s.recv(65536)
            if not b:
                break
            data += b
            if b'"subscribed"' in data:
                break
    except socket.timeout:
        pass
    s.close()
    return [json.loads(l) for l in data.decode().splitlines() if l.strip()]
def codes(msgs):
    return [m.get("code") for m in msgs if m.get("type") == "error"]
auth = json.dumps({"type": "auth", "token": token}).encode() + b"\n"
ok = True
def check(cond, what, m):
    global ok
    if not cond:
        print(what, m)
        ok = False
m = session([auth, b"\xff\xfe\x80\n"])
check(codes(m) == ["bad_request"], "invalid UTF-8:", m)
m = session([auth, b'{"type":"subscribe","topics":["hazards"],"since_seq":18446744073709551615}\n'])
check("history_truncated" not in codes(m) and any(x.get("type") == "subscribed" for x in m), "since_seq max:", m)
m = session([b"this is not json\n"])
check(codes(m) == ["auth_required"], "pre-auth garbage:", m)
for _ in range(3):
    session([json.dumps({"type": "auth", "token": "wrong-token!"}).encode() + b"\n"], src="127.0.0.3")
m = session([auth], src="127.0.0.3")
check(codes(m) == ["auth_rate_limited"], "guessed tokens:", m)
sys.exit(0 if ok else 1)
EOF

# 4. Disk full.
if [ $disk_case = 1 ]; then
  dd if=/dev/zero of="$work/state/filler" bs=4k 2>/dev/null
  dd if=/dev/zero of="$work/state/filler2" bs=64 2>/dev/null
  # A dead spot whose level changes every sample: an update event every
  # 200 ms (update_interval_ms = 0). A full file system still takes
  # appends into the log's last, partly used page; 20 updates overflow it.
  wifi -95
  for i in $(seq 20); do wifi $((-95 - i % 2)); sleep 0.25; done
  during=$(ctl --json active 2>&1)
  wifi -50
  sleep 2
  rm -f "$work/state/filler" "$work/state/filler2"
  sleep 2
  after=$(ctl --json active 2>&1)
  kill "$pid"; wait "$pid" 2>/dev/null
  verdict=$(python3 - "$work/state/hazards.jsonl" <<'EOF'
import json, sys
seqs = []
for l in open(sys.argv[1]):
    m = json.loads(l)
    assert m["type"] == "hazard", l
    seqs.append(m["seq"])
assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), seqs
print(len(seqs))
EOF
  )
  if printf '%s' "$during" | grep -q '"hazard_log"' && ! printf '%s' "$after" | grep -q '"hazard_log"' && [ -n "$verdict" ]; then
    pass "disk full: disk_full(hazard_log) raised and cleared; $verdict events on disk, contiguous, one per line"
  else
    fail "disk full" "during: $(printf '%s' "$during" | grep -c hazard_log), after: $(printf '%s' "$after" | grep -c hazard_log), log: $verdict"
    printf '%s\n' "$during" | head -20
  fi
else
  echo "SKIP  disk full: needs root (mount -t tmpfs)"
fi
echo "$fails failure(s)"
exit "$fails"

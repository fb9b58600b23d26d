#!/usr/bin/env bash
# sweeps/smoke.yml on a real local Ray cluster (2 CPUs, every connection on 127.0.0.1, token
# authentication on): one worker is killed while its cell runs; every cell must finish with the
# metrics of a serial run, and a --resume rerun must do no work. The cluster is stopped by its
# own process group id. Needs ".[distributed]" installed in the active venv.
set -euo pipefail
cd "$(dirname "$0")/.."

work="$(mktemp -d "${TMPDIR:-/tmp}/sma-ray.XXXXXX")"
# this run's own token (Ray's generator writes ~/.ray/auth_token: HOME points it at $work), named
# by RAY_AUTH_TOKEN_PATH for the head, the workers and every sma-gym command below
HOME="$work" ray get-auth-token --generate >/dev/null 2>&1
mv "$work/.ray/auth_token" "$work/auth_token"
export RAY_AUTH_TOKEN_PATH="$work/auth_token"
export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0  # Ray then binds and resolves the loopback
port="$(python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"

group=""
sweep_pid=""
stop_cluster() {  # TERM to the cluster's process group, KILL what is left after 10 s
    if [ -n "$sweep_pid" ]; then kill -KILL "$sweep_pid" 2>/dev/null || true; fi  # a driver left running
    [ -n "$group" ] || return 0
    kill -TERM -- "-$group" 2>/dev/null || return 0
    for _ in $(seq 100); do kill -0 -- "-$group" 2>/dev/null || break; sleep 0.1; done
    kill -KILL -- "-$group" 2>/dev/null || true
    for _ in $(seq 100); do  # the workers (each in a group of its own) exit with their raylet
        pgrep -f -- "$work/ray" >/dev/null || break
        sleep 0.1
    done
    if pgrep -f -- "$work/ray" >/dev/null; then echo "processes of the cluster outlived it:"; pgrep -af -- "$work/ray"; exit 1; fi
    echo "[${SECONDS} s] stopped the cluster (process group $group); none of its processes is left"
}
trap stop_cluster EXIT
trap 'exit 1' INT TERM HUP PIPE  # a signal also runs the EXIT trap
# --block keeps the daemons in the process group of `ray start`; setsid makes that group ours alone
setsid ray start --head --block --node-ip-address=127.0.0.1 --port="$port" --num-cpus=2 \
    --include-dashboard=false --disable-usage-stats --temp-dir="$work/ray" >"$work/head.raw" 2>&1 &
head_pid=$!
for _ in $(seq 50); do  # setsid has made `ray start` the leader of a new group
    [ "$(ps -o pgid= -p "$head_pid" | tr -d ' ')" = "$head_pid" ] && group="$head_pid" && break
    sleep 0.1
done
[ -n "$group" ] || { echo "ray start did not get a process group of its own"; exit 1; }
# the serial reference run, while the head starts
sma-gym sweep sweeps/smoke.yml --serial --out "$work/serial" --no-plots >"$work/serial.log" &
serial_pid=$!
for _ in $(seq 120); do
    sed 's/\x1b\[[0-9;]*m//g' "$work/head.raw" >"$work/head.log"  # without the colours
    grep -q "Ray runtime started" "$work/head.log" && break
    kill -0 "$head_pid" 2>/dev/null || { cat "$work/head.log"; exit 1; }
    sleep 0.5
done
grep -q "Local node IP: 127.0.0.1" "$work/head.log" || { echo "the head is not on the loopback:"; cat "$work/head.log"; exit 1; }
echo "[${SECONDS} s] Ray head on 127.0.0.1:$port (process group $group)"
wait "$serial_pid"
echo "[${SECONDS} s] serial run done"

sma-gym sweep sweeps/smoke.yml --address "127.0.0.1:$port" --out "$work/cluster" >"$work/cluster.log" 2>&1 &
sweep_pid=$!
victim_cell="$work/cluster/train-td3-ekf_ui-none-tiny-s0"
for _ in $(seq 600); do [ -s "$victim_cell/attempts.json" ] && break; sleep 0.1; done
victim="$(python -c 'import json, sys; print(json.load(open(sys.argv[1]))[0]["pid"])' "$victim_cell/attempts.json")"
# a worker leads a group of its own; its parent, the raylet, is in the cluster's group
parent="$(ps -o ppid= -p "$victim" | tr -d ' ')"
[ "$(ps -o pgid= -p "$parent" | tr -d ' ')" = "$group" ] || { echo "worker $victim is not our cluster's"; exit 1; }
kill -KILL "$victim"
echo "[${SECONDS} s] killed worker $victim while it ran $(basename "$victim_cell")"
wait "$sweep_pid" || { cat "$work/cluster.log"; exit 1; }
cat "$work/cluster.log"
echo "[${SECONDS} s] cluster run done"

python - "$work/serial" "$work/cluster" <<'EOF'
import json, pathlib, sys
serial, cluster = map(pathlib.Path, sys.argv[1:])
names = sorted(p.parent.name for p in serial.glob("*/metrics.json"))
assert names and names == sorted(p.parent.name for p in cluster.glob("*/metrics.json")), names
for name in names:
    a, b = (json.loads((root / name / "metrics.json").read_text()) for root in (serial, cluster))
    assert a["metrics"] == b["metrics"], f"{name}: the cluster's metrics differ from the serial run's"
attempts = json.loads((cluster / "train-td3-ekf_ui-none-tiny-s0" / "attempts.json").read_text())
assert len(attempts) == 2, f"expected the killed cell to run twice, got {len(attempts)} attempts"
print(f"{len(names)} cells: the same metrics as the serial run; the killed cell ran again")
EOF

before="$(stat -c '%n %Y' "$work"/cluster/*/metrics.json "$work"/cluster/*/attempts.json | sort)"
sma-gym sweep sweeps/smoke.yml --address "127.0.0.1:$port" --out "$work/cluster" --resume --no-plots \
    >"$work/resume.log"
head -1 "$work/resume.log"
grep -q "0 to run" "$work/resume.log"
[ "$before" = "$(stat -c '%n %Y' "$work"/cluster/*/metrics.json "$work"/cluster/*/attempts.json | sort)" ]
echo "[${SECONDS} s] --resume: no cell ran again"
rm -rf "$work"

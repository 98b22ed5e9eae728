#!/usr/bin/env bash
# Reproduces, deterministically, how a frozen robot stalled the realtime sim (docs/reliability.md "A frozen robot
# and shared memory"): robot 2 of a realtime paper_fig8 run (factor 2) is frozen for 2 s by gdb at the moment one of
# its threads releases the interprocess mutex of its own Fast DDS shared-memory port, i.e. while it still holds it,
# as a SIGSTOP landing in that window does. The sim's publish to robot 2 then waits on that mutex.
#
#   bash scripts/repro_frozen_listener.sh shm    # shared-memory user data (before the fix): the sim stalls ~80 samples
#   bash scripts/repro_frozen_listener.sh        # amphi run's realtime profile: no such port, robot 2 frozen at a
#                                                # random point instead; the sim stalls 0 samples
# Prints the sim's skipped_samples and every robot's held_commands. Needs gdb and ptrace of own children (it attaches
# only to the robot process this script's run started). Local only: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$here/scripts/env.sh"
command -v gdb >/dev/null || { echo "repro_frozen_listener: gdb is not installed" >&2; exit 2; }
transport="${1:-default}"
case "$transport" in shm|default) ;; *) echo "repro_frozen_listener: argument must be shm or nothing" >&2; exit 2;; esac
out="$(mktemp -d /tmp/amphi_frozen.XXXXXX)"
domain=$((150 + RANDOM % 60))
if [ "$transport" = shm ]; then  # the profile amphi run wrote before the fix (its own, without the loopback locator)
  python -c "from amphi_cli.orchestrator.dds import fastdds_profile; print(fastdds_profile())" > "$out/shm_profile.xml"
  export FASTRTPS_DEFAULT_PROFILES_FILE="$out/shm_profile.xml"
fi
amphi run "$here/config/paper_fig8.yaml" --duration 32 --domain-id "$domain" --run-dir "$out/run" --json "$out/summary.json" \
  --mode realtime --realtime-factor 2 > "$out/stdout.txt" 2> "$out/stderr.txt" &
orch=$!
trap 'kill "$orch" 2>/dev/null || true' EXIT
for _ in $(seq 1 100); do [ -f "$out/run/pids.json" ] && break; sleep 0.2; done
pid_of() { python -c "import json,sys; print(json.load(open(sys.argv[1]))['children'][sys.argv[2]])" "$out/run/pids.json" "$1"; }
r2="$(pid_of robot2)"
for _ in $(seq 1 300); do grep -q "nodes ready after" "$out/stderr.txt" && break; sleep 0.1; done
sleep 5  # the fault lands mid-run, at sim time ~10 s (not a wait for a condition)
port="$(for t in /proc/"$r2"/task/*; do cat "$t/comm"; done | sed -n 's/^dds\.shm\.\([0-9]*\)$/\1/p' \
  | awk '$1 < 7000 || $1 >= 7400' | head -1)"
if [ -n "$port" ]; then
  range="$(grep "fastrtps_port$port\$" /proc/"$r2"/maps | head -1 | awk '{print $1}')"
  lo="0x${range%-*}"; hi="0x${range#*-}"
  echo "robot 2 (pid $r2) listens on shared-memory port $port: freezing it inside that port's mutex for 2 s"
  # symbols of libc only while attaching: a full load takes ~1 s, long enough for the sim's shared-memory watchdog
  # to give up on the frozen port and re-create it, and the freeze would then hold nobody's mutex
  gdb -p "$r2" -batch -nx -iex "set auto-solib-add off" -ex "set pagination off" -ex "sharedlibrary libc.so" \
    -ex "break pthread_mutex_unlock if (unsigned long)\$rdi >= $lo && (unsigned long)\$rdi < $hi" \
    -ex continue -ex "shell sleep 2" -ex "sharedlibrary libfastrtps" -ex "bt 3" -ex delete -ex detach \
    > "$out/gdb.txt" 2>&1
else
  echo "robot 2 (pid $r2) has no shared-memory listening port: freezing it at a random point for 2 s"
  gdb -p "$r2" -batch -nx -ex "shell sleep 2" -ex detach > "$out/gdb.txt" 2>&1
fi
wait "$orch" || { echo "repro_frozen_listener: the run failed, see $out/stderr.txt" >&2; exit 1; }
trap - EXIT
python - "$out/summary.json" <<'PY'
import json, sys
x = json.load(open(sys.argv[1]))["extra"]
print(f"sim skipped_samples (behind the wall clock): {x['skipped_samples']}")
print(f"held_commands per robot: {x['held_commands']}  (robot 2 frozen ~80 samples; the others 0 unless the sim stalled)")
PY
echo "run directory: $out"

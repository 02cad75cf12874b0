#!/usr/bin/env bash
# Runs a command with every CPU it may use kept out of idle: one SCHED_IDLE busy loop
# per CPU of this script's affinity, which any normal process preempts at once. A
# diagnosis, not a deployment setting (it burns those cores): it shows how much of a
# latency is the CPU waking from idle (bench/README.md, "What a sleeping hop waits for").
#
#   bench/keep-awake.sh target/release/hop-latency --modes sleep --transports iceoryx2
set -euo pipefail
if [ $# -eq 0 ]; then
  echo "usage: bench/keep-awake.sh COMMAND [ARGS...]" >&2
  exit 2
fi
for tool in chrt taskset; do
  command -v "$tool" > /dev/null || { echo "keep-awake: $tool is missing (util-linux)" >&2; exit 2; }
done
# The CPUs this script may run on ("0-3,6"), one by one.
cpus=()
IFS=, read -ra ranges <<< "$(taskset -pc $$ | sed 's/.*: //')"
for r in "${ranges[@]}"; do
  for ((c = ${r%-*}; c <= ${r#*-}; c++)); do cpus+=("$c"); done
done
spinners=()
child=
stop() {
  [ -n "$child" ] && kill -TERM "$child" 2> /dev/null || true
  [ ${#spinners[@]} -gt 0 ] && kill "${spinners[@]}" 2> /dev/null || true
  wait 2> /dev/null || true
}
trap stop EXIT
trap 'exit 130' INT TERM HUP PIPE
for cpu in "${cpus[@]}"; do
  chrt --idle 0 taskset -c "$cpu" bash -c 'while :; do :; done' &
  spinners+=("$!")
done
"$@" &
child=$!
status=0
wait "$child" || status=$?
child=
exit "$status"

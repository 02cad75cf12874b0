#!/usr/bin/env bash
# Runs a command with every CPU kept out of idle: one SCHED_IDLE busy loop per CPU,
# which any normal process preempts at once. A diagnosis, not a deployment setting
# (it burns every core): it shows how much of a latency is the CPU waking from idle
# (bench/README.md, "What a sleeping hop waits for").
#
#   bench/keep-awake.sh target/release/hop-latency --modes sleep --transports iceoryx2
set -euo pipefail
if [ $# -eq 0 ]; then
  echo "usage: bench/keep-awake.sh COMMAND [ARGS...]" >&2
  exit 2
fi
for tool in chrt taskset nproc; do
  command -v "$tool" > /dev/null || { echo "keep-awake: $tool is missing (util-linux, coreutils)" >&2; exit 2; }
done
spinners=()
stop() { kill "${spinners[@]}" 2> /dev/null || true; wait "${spinners[@]}" 2> /dev/null || true; }
trap stop EXIT
for cpu in $(seq 0 $(( $(nproc) - 1 ))); do
  chrt --idle 0 taskset -c "$cpu" bash -c 'while :; do :; done' &
  spinners+=("$!")
done
"$@"

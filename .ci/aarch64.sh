#!/usr/bin/env bash
# CI, after the tests: lidarflow on aarch64 (README, "ARM robot computers"). Cross-builds
# the robot set (--no-default-features) and runs, under qemu-user:
#   1. the Velodyne and Ouster golden tests (VeloView's ground truth, ouster-sdk's
#      digests, on ../shared/data);
#   2. `lidarflow export` of a simulated VLP-16 and OS1-64 drive, and of the real
#      VLP-16 capture when ../shared/data is there: every file must equal the x86-64
#      binary's, byte for byte;
#   3. a short graph (decode -> filter -> ground -> cluster -> record, a pcap replayed
#      as fast as the graph takes it), each node started under qemu with --prefix:
#      every frame must reach the recorder.
# Timings under emulation mean nothing and are not checked. The aarch64 builds use
# opt-level 1 (CARGO_PROFILE_RELEASE_OPT_LEVEL below): the same code and bytes at
# 30 % less time (269 s vs 387 s for this script on 2 cores), keeping CI
# under its 45 minutes; the deployed binary is the README's plain --release build.
# Needs Debian's
# gcc-aarch64-linux-gnu and qemu-user (installed here as root or with sudo) and the
# rustup target; the x86-64 binary (target/release/lidarflow) the tests built.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { echo "== aarch64: $*"; }
fail() { echo "== aarch64: FAILED: $*" >&2; exit 1; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo -n "$@"; else return 1; fi; }

target=aarch64-unknown-linux-gnu
sysroot=/usr/aarch64-linux-gnu
qemu="qemu-aarch64 -L $sysroot"
if ! command -v aarch64-linux-gnu-gcc >/dev/null || ! command -v qemu-aarch64 >/dev/null; then
    say "installing gcc-aarch64-linux-gnu and qemu-user (Debian)"
    as_root apt-get update -qq &&
        as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
            gcc-aarch64-linux-gnu qemu-user >/dev/null ||
        fail "cannot install gcc-aarch64-linux-gnu and qemu-user (not root, no sudo?)"
fi
if ! rustup target list --installed | grep -qx "$target"; then
    say "rustup target add $target"
    rustup target add "$target"
fi

say "decoder golden tests under qemu"
cross_opt="CARGO_PROFILE_RELEASE_OPT_LEVEL=1"
env "$cross_opt" cargo test --release --target "$target" -p lidarflow-velodyne -p lidarflow-ouster --test golden

say "cargo build --release -p lidarflow --no-default-features --target $target (opt-level 1)"
env "$cross_opt" cargo build --release -p lidarflow --no-default-features --target "$target"
arm="target/$target/release/lidarflow"
x86=target/release/lidarflow
[ -x "$x86" ] || cargo build --release -p lidarflow
python3 -c "import sys; h = open(sys.argv[1], 'rb').read(20); \
assert h[:4] == b'\x7fELF' and int.from_bytes(h[18:20], 'little') == 183" "$arm" ||
    fail "$arm is not an aarch64 (EM_AARCH64) executable"

work=target/aarch64-ci
rm -rf "$work"
mkdir -p "$work"

say "export: the aarch64 binary writes the x86-64 binary's bytes"
same_export() { # name, capture, decoder arguments...
    local name=$1 capture=$2
    shift 2
    "$x86" export "$capture" "$@" --out "$work/$name-x86" >/dev/null
    $qemu "$arm" export "$capture" "$@" --out "$work/$name-arm" >/dev/null
    local files
    files=$(find "$work/$name-x86" -type f | wc -l)
    [ "$files" -gt 0 ] || fail "$name: the export wrote no file"
    diff -r "$work/$name-x86" "$work/$name-arm" >/dev/null ||
        fail "$name: the aarch64 export differs from the x86-64 one"
    echo "   $name: $files frames, identical"
}
"$x86" sim --model VLP-16 --seconds 2 --out "$work/vlp16" >/dev/null
same_export vlp16-sim "$work/vlp16/capture.pcap" --model VLP-16
"$x86" sim --model OS1-64 --mode 1024x10 --seconds 1 --out "$work/os1" >/dev/null
same_export os1-64-sim "$work/os1/capture.pcap" --metadata "$work/os1/metadata.json"
real=../shared/data/velodyne/vlp16_1200rpm_50frames.pcap
if [ -f "$real" ]; then
    same_export vlp16-real "$real" --model VLP-16
else
    echo "   SKIPPED the real capture: ../shared/data is absent"
fi

say "a short graph, each node under qemu (--prefix)"
cat > "$work/graph.toml" <<TOML
name = "aarch64-ci-$$"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "pcap://vlp16/capture.pcap"
speed = "max"

[nodes.crop]
kind = "filter"
input = "lidar"
crop_range_m = [0.5, 60.0]

[nodes.ground]
kind = "ground"
input = "crop"

[nodes.cluster]
kind = "cluster"
input = "ground"

[nodes.rec]
kind = "record"
input = "cluster"
dir = "frames"
TOML
$qemu "$arm" check "$work/graph.toml" >/dev/null || fail "the graph does not check"
$qemu "$arm" run "$work/graph.toml" --quiet --prefix "$qemu" --report "$work/report.json" ||
    fail "the graph run failed"
python3 - "$work/report.json" "$work/frames" <<'PY'
import json, os, sys
report = json.load(open(sys.argv[1]))
stages = {s["name"]: s for s in report["stages"]}
made = stages["lidar"]["frames_out"]
assert made >= 15, f"the source made {made} frames"
for name, s in stages.items():
    assert s["frames_out"] == made and s["dropped"] == 0, f"{name}: {s['frames_out']} of {made} frames, {s['dropped']} dropped"
files = len([f for f in os.listdir(sys.argv[2]) if f.endswith(".pcd")])
assert files == made, f"the recorder wrote {files} of {made} frames"
print(f"   {made} frames through 5 nodes under qemu, every one recorded")
PY
say "ok"

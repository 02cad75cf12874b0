#!/usr/bin/env bash
# The test command (README, "Quick start"; `.ci/run` runs it too): installs what the
# tests need beyond Rust, once, into target/, then runs every test of the workspace.
#
# - Foxglove's own WebSocket client (npm) for crates/lidarflow/tests/viewer.rs;
# - eclipse-zenoh + rosbags + xxhash (a Python venv) for crates/lidarflow/tests/ros2.rs and
#   rosbag.rs (and a second venv with a Zenoh 1.6.2 that rmw_zenoh ships), and in
#   it the lidarflow Python package (`pip install ./python`, numpy, maturin) for
#   crates/lidarflow/tests/python.rs (scikit-learn for its DBSCAN example);
# - net.core.rmem_max >= 32 MiB for crates/lidarflow/tests/overload.rs (as a deployment
#   sets it: README, "Deploy on a robot");
# - iproute2's `ip` (and root) for the network namespaces of crates/lidarflow/tests/bridge.rs.
#
# A test whose peer is missing fails, it does not pass silently. To run without them
# on purpose: LIDARFLOW_ALLOW_SKIP=1 ./test.sh (those tests then print SKIPPED).
# Extra arguments go to `cargo test` (e.g. ./test.sh -p lidarflow --test e2e viewer::).
set -euo pipefail
cd "$(dirname "$0")"

say() { echo "== test.sh (at ${SECONDS} s): $*"; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo -n "$@"; else return 1; fi; }
apt_install() {
    command -v apt-get >/dev/null || return 1
    as_root apt-get update -qq && as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

want=33554432
if [ "$(cat /proc/sys/net/core/rmem_max)" -lt "$want" ]; then
    say "raising net.core.rmem_max to $want for the overload test"
    as_root sysctl -q -w net.core.rmem_max="$want" ||
        say "WARNING: cannot raise net.core.rmem_max (not root, no sudo): the overload test will fail (sudo sysctl -w net.core.rmem_max=$want, or LIDARFLOW_ALLOW_SKIP=1)"
fi

if ! command -v ip >/dev/null; then
    say "installing iproute2 (Debian) for the bridge test's network namespaces"
    apt_install iproute2 || say "WARNING: no \`ip\`: the bridge test will fail (or LIDARFLOW_ALLOW_SKIP=1)"
fi

client=target/foxglove-client
if [ ! -d "$client/node_modules/@foxglove/ws-protocol" ]; then
    if ! command -v npm >/dev/null; then
        say "installing Node.js and npm (Debian packages nodejs, npm) for the viewer test"
        apt_install nodejs npm || say "WARNING: no npm and cannot install it: the viewer test will fail"
    fi
    if command -v npm >/dev/null; then
        say "installing Foxglove's protocol client into $client (once, 8 MB)"
        mkdir -p "$client"
        npm install --prefix "$client" --no-audit --no-fund --silent \
            @foxglove/ws-protocol@0.8.0 protobufjs@7.6.6 ws@8.23.2
    fi
fi

venv=target/ci-venv
if ! "$venv/bin/python" -c "import zenoh, rosbags, numpy, maturin, sklearn, xxhash" 2>/dev/null; then
    if ! python3 -m venv --help >/dev/null 2>&1 || ! python3 -c "import ensurepip" 2>/dev/null; then
        say "installing python3-venv (Debian) for the ROS 2 test"
        apt_install python3-venv || say "WARNING: cannot create a Python venv: the ROS 2 test will fail"
    fi
    say "creating $venv with eclipse-zenoh, rosbags, xxhash, numpy, maturin and scikit-learn (once)"
    rm -rf "$venv"
    python3 -m venv "$venv" &&
        "$venv/bin/pip" install --quiet --disable-pip-version-check \
            "eclipse-zenoh==1.10.2" "rosbags==0.11.9" "numpy>=1.22" "maturin==1.16.0" \
            "scikit-learn==1.9.1" "xxhash==3.6.0" ||
        say "WARNING: the venv could not be made: the ROS 2 and Python-stage tests will fail"
fi
# A Zenoh that rmw_zenoh ships (1.6.2: rmw_zenoh 0.1.8, 0.2.9, 0.6.6; their latest 1.8.0
# has no wheel on PyPI) for the test that speaks to it (crates/lidarflow/tests/ros2.rs).
venv16=target/zenoh-1.6-venv
if ! "$venv16/bin/python" -c "import importlib.metadata as m, rosbags, numpy, xxhash; assert m.version('eclipse-zenoh') == '1.6.2'" 2>/dev/null; then
    say "creating $venv16 with eclipse-zenoh 1.6.2 (rmw_zenoh's), rosbags, xxhash, numpy (once)"
    rm -rf "$venv16"
    python3 -m venv "$venv16" &&
        "$venv16/bin/pip" install --quiet --disable-pip-version-check \
            "eclipse-zenoh==1.6.2" "rosbags==0.11.9" "numpy>=1.22" "xxhash==3.6.0" ||
        say "WARNING: the Zenoh 1.6 venv could not be made: its ROS 2 test will fail"
fi
# The Python stages' package (crates/lidarflow/tests/python.rs), rebuilt from python/
# every run (cargo's incremental build: seconds when nothing changed). Its dependencies
# compile with the workspace's features (python/Cargo.toml's feature alignment), so the
# test build below reuses them.
if [ -x "$venv/bin/maturin" ]; then
    say "pip install ./python into $venv"
    PATH="$PWD/$venv/bin:$PATH" "$venv/bin/pip" install --quiet --disable-pip-version-check \
        --no-build-isolation ./python ||
        say "WARNING: the lidarflow Python package did not build: the Python-stage tests will fail"
fi

# The example stage's programs, which the `exec` tests run: Cargo builds a package's
# binaries for its integration tests, so building the example's one (`by_hand`) with
# --workspace builds them with the workspace's features, which the test build below
# then reuses (a `cargo build -p rust-stage` compiled ~120 crates twice, with others).
say "cargo test --workspace --release --test by_hand --no-run (the example stage's programs)"
cargo test --workspace --release --test by_hand --no-run
say "cargo test --workspace --release $*"
exec cargo test --workspace --release "$@"

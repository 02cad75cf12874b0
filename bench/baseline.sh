# Sourced by the benchmarks that compare this tree with an earlier commit
# (bench/pacing, bench/udp, bench/replay): `baseline_binary REV` builds that commit's lidarflow once,
# from a git worktree, into $TARGET/bench-baseline-REV, and prints the binary's path.
baseline_binary() {
    local rev=$1 dir="${TARGET:-target}/bench-baseline-$1"
    if [ ! -x "$dir/release/lidarflow" ]; then
        echo "== building the baseline $rev (once, into $dir)" >&2
        local src
        src=$(mktemp -d)/baseline
        git worktree add -f -q "$src" "$rev" >&2
        (cd "$src" && CARGO_TARGET_DIR="$OLDPWD/$dir" cargo build --release -q -p lidarflow) >&2 ||
            { git worktree remove --force "$src"; return 1; }
        git worktree remove --force "$src"
    fi
    echo "$dir/release/lidarflow"
}

# `bench_against REV WORK`: builds this tree's lidarflow ($NEW) and the baseline's
# ($BASE), empties WORK, and prints the machine and what is compared with what.
bench_against() {
    local rev=$1 work=$2
    cargo build --release -q -p lidarflow
    NEW=${TARGET:-target}/release/lidarflow
    BASE=$(baseline_binary "$rev")
    rm -rf "$work"
    mkdir -p "$work"
    echo "== machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg), rmem_max $(cat /proc/sys/net/core/rmem_max)"
    echo "== baseline $rev ($(git log -1 --format=%s "$rev" | cut -c1-60)...) against $(git rev-parse --short HEAD)$(git diff --quiet || echo ' + uncommitted changes')"
}

# Sourced by the benchmarks that compare this tree with an earlier commit
# (bench/pacing, bench/udp): `baseline_binary REV` builds that commit's lidarflow once,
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

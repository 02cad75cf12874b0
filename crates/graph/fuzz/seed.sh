#!/bin/sh
# Seeds the parse_graph corpus (gitignored) with the example graphs and the test graphs.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$here/../../..
mkdir -p "$here/corpus/parse_graph"
cp "$root"/graphs/*.toml "$root"/crates/graph/tests/good/*.toml "$root"/crates/graph/tests/bad/*.toml \
    "$here/corpus/parse_graph/"
echo "seeded $(ls "$here/corpus/parse_graph" | wc -l) files into $here/corpus/parse_graph"

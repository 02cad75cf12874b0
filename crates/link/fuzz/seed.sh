#!/usr/bin/env bash
# Seeds the decode corpus with two bridge messages: a header with no points and one
# with two points (crates/link/src/lib.rs: 76-byte header "LFB1", 24-byte points).
set -euo pipefail
cd "$(dirname "$0")"
mkdir -p corpus/decode
python3 - <<'PY'
import struct

def message(points):
    head = b"LFB1" + struct.pack("<QQQQQQII4f", 7, 42, 1, 2, 3, 4, 0, len(points), 0, 0, 1, 0)
    body = b"".join(struct.pack("<fffHBBIHBB", *p) for p in points)
    return head + body

open("corpus/decode/empty", "wb").write(message([]))
open("corpus/decode/two", "wb").write(message([(1, 2, 3, 100, 5, 0, 1000, 2, 1, 0),
                                               (4, 5, 6, 200, 6, 1, 2000, 3, 2, 0)]))
PY
echo "seeded $(ls corpus/decode | wc -l) files"

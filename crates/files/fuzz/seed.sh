#!/usr/bin/env bash
# Seeds the read_points corpus with small valid files of several formats; the fuzz
# target reads the first byte as the format selector (Format::ALL order), so each
# seed is selector + file bytes.
set -euo pipefail
cd "$(dirname "$0")"
mkdir -p corpus/read_points
# A two-point ascii PCD (format 1 = pcd-ascii), a KITTI scan of two points (format 9),
# an XYZ text (format 5) and a CSV with a header (format 6).
printf '\x01# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3 4\n5 6 7 8\n' > corpus/read_points/pcd_ascii
printf '\x09\x00\x00\x80\x3f\x00\x00\x00\x40\x00\x00\x40\x40\x00\x00\x00\x3f' > corpus/read_points/kitti
printf '\x051 2 3 4\n5 6 7 8\n' > corpus/read_points/xyz
printf '\x06x,y,z,intensity\n1,2,3,4\n5,6,7,8\n' > corpus/read_points/csv
printf '\x04ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n' > corpus/read_points/ply_ascii
echo "seeded $(ls corpus/read_points | wc -l) files"

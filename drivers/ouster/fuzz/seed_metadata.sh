#!/bin/sh
# Seeds the metadata corpus (gitignored) with the real sensor metadata files under
# ../shared/data/ouster (never copied into the repository); skips when that folder is absent.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
data=${LIDARFLOW_DATA:-$here/../../../../shared/data}/ouster
mkdir -p "$here/corpus/metadata"
if [ ! -d "$data" ]; then
    echo "no $data: the metadata corpus starts empty" >&2
    exit 0
fi
for f in "$data"/*.json; do
    case "$f" in *_digest.json) continue ;; esac
    cp "$f" "$here/corpus/metadata/"
done
echo "seeded $(ls "$here/corpus/metadata" | wc -l) files into $here/corpus/metadata"

#!/bin/sh
# Converts the L19 OSGB files of one production5 tile to OBJ with OpenSceneGraph's osgconv,
# for bench_simplify (used until citylod's own OSGB reader lands).
# Usage: make_obj.sh [tile (default Tile_+000_+012)] [out dir (default /tmp/citylod-bench-simplify)]
set -eu
tile=${1:-Tile_+000_+012}
out=${2:-/tmp/citylod-bench-simplify}
data=$(dirname "$0")/../../../shared/data/cc-osgb-production5/Data/$tile
mkdir -p "$out"
for f in "$data"/*_L19_*.osgb; do
  osgconv "$f" "$out/$(basename "$f" .osgb).obj" > /dev/null
done
ls "$out"/*.obj

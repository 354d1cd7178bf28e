#!/usr/bin/env bash
# Seeds for `make fuzz`: settings JSON (every profile's resolved settings),
# one exported AI2-THOR scene (the template the import target mutates) and
# its four JSON files as inputs, and a few HDF5-description inputs.
set -euo pipefail
B=${1:-build-fuzz}
F=$B/fuzz
mkdir -p "$F"/corpus_config "$F"/corpus_ai2thor "$F"/corpus_h5 "$F"/seeds_config "$F"/seeds_ai2thor "$F"/seeds_h5
Z=$B/bin/zsnav
if [ ! -f "$F/world/world.json" ]; then
  ASAN_OPTIONS=detect_leaks=0 "$Z" world --family thor --profile tiny --seed 1 --out "$F/world" >/dev/null 2>&1
fi
if [ ! -d "$F/export" ]; then
  ASAN_OPTIONS=detect_leaks=0 "$Z" export ai2thor --world "$F/world" --out "$F/export" >/dev/null 2>&1
fi
scene=$(ls "$F/export" | head -1)
# The template: one scene folder (its name says the family), without the
# 1.5 m visibility map, so the fuzzed visible_object_map.json is the one read.
rm -rf "$F/template" && mkdir -p "$F/template" && cp -r "$F/export/$scene" "$F/template/$scene"
rm -f "$F/template/$scene/visible_object_map_1.5.json"
i=0
for f in graph.json grid.json visible_object_map.json metadata.json; do
  [ -f "$F/template/$scene/$f" ] && { printf "\\x$(printf %02x $i)" | cat - "$F/template/$scene/$f" > "$F/seeds_ai2thor/$f"; }
  i=$((i + 1))
done
for stage in crops tfg uoi; do
  ASAN_OPTIONS=detect_leaks=0 "$Z" stage $stage --world "$F/world" --print-config > "$F/seeds_config/$stage.json" 2>/dev/null || true
done
cp "$F/world/world.json" "$F/seeds_config/world.json"
seq 1 400 > "$F/numbers.txt"
for n in 1 2 3 4; do head -c $((n * 64)) "$F/numbers.txt" > "$F/seeds_h5/bytes$n"; done

#!/usr/bin/env bash
# Proves a refactor changed no result: runs the same pipeline with two
# zsnav binaries into the same folder, one after the other, and compares
# every artifact byte for byte (world.mk, which names the binary, aside).
#   scripts/same_bytes.sh OLD_BIN NEW_BIN [PROFILE] [FAMILY] [TRAIN_STEPS]
# PROFILE tiny (default) takes a few minutes; default about an hour per binary.
# An HDF5 file whose bytes differ is compared by content (h5diff: every
# dataset and attribute) and counted apart. With SAME_BYTES_OLD_TIMING=1
# the files whose names or rows came from thread timing before checkpoints
# fell at fixed steps (snapshots, curves, select's choice) are left out.
set -euo pipefail
old=$1 new=$2 profile=${3:-tiny} family=${4:-thor} steps=${5:-}
dir=${SAME_BYTES_DIR:-/tmp/zsnav-same-bytes}/$family-$profile
run() {
  local z=$1
  rm -rf "$dir"
  "$z" plan --family "$family" --profile "$profile" --seed 1 --out "$dir" >/dev/null
  make --no-print-directory -s -f "$dir/world.mk" -j2 Z="$z" all perception 2>/dev/null
  "$z" train --world "$dir" --model baseline --out "$dir/baseline.h5" --workers 1 --quiet ${steps:+--steps $steps} >/dev/null
  "$z" select --world "$dir" --checkpoints "$dir/baseline.h5" --out "$dir/select.json" >/dev/null
  "$z" evaluate --world "$dir" --agent baseline --checkpoint "$dir/baseline.h5" --split test --seeds 1 \
    --out "$dir/eval_test.json" >/dev/null
}
run "$old"
rm -rf "$dir.old" && mv "$dir" "$dir.old"
run "$new"
timing='\.snapshots/|\.curves\.|\.best\.h5|select\.json'
[ "${SAME_BYTES_OLD_TIMING:-0}" = 1 ] || timing='^$'
n=0 bad=0 content=0
while IFS= read -r f; do
  rel=${f#"$dir.old/"}
  [ "$rel" = world.mk ] && continue
  [[ "$rel" =~ $timing ]] && continue
  n=$((n + 1))
  if cmp -s "$f" "$dir/$rel"; then continue; fi
  if [[ "$rel" == *.h5 ]] && [ -f "$dir/$rel" ] && h5diff -q "$f" "$dir/$rel" >/dev/null 2>&1; then
    echo "same content, other bytes: $rel"; content=$((content + 1)); continue
  fi
  echo "differs: $rel"; bad=$((bad + 1))
done < <(find "$dir.old" -type f | sort)
extra=$(comm -13 <(cd "$dir.old" && find . -type f | sort) <(cd "$dir" && find . -type f | sort) |
  grep -v world.mk | grep -Ev "$timing" || true)
[ -n "$extra" ] && { echo "only in the new run:"; echo "$extra"; bad=$((bad + 1)); }
echo "same_bytes: $((n - bad - content)) of $n files identical, $content the same HDF5 content," \
  "$bad different ($family $profile${steps:+, $steps training steps})"
[ $bad -eq 0 ]

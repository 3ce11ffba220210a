#!/usr/bin/env bash
# Bakes and previews the paper's seven examples (scenes/paper/, issue 14) at their preview sizes and copies
# one frame of each to docs/images/paper_NAME.png, the pictures of the README's "The paper's examples".
# The *_paper.json files beside them are the same scenes at the paper's grids (hours each; not baked here).
#   bash scripts/paper.sh [NAME ...]      (after a build: build/engine/meltburn; default: all seven)
# MELTBURN=path/to/meltburn and OUT=dir (default out/paper) override the binary and the bake directory.
# About 15 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${MELTBURN:-build/engine/meltburn}
OUT=${OUT:-out/paper}
IMG=docs/images
[ -x "$BIN" ] || { echo "paper.sh: $BIN not built (cmake --build build)" >&2; exit 1; }
mkdir -p "$IMG"

# figure, scene, frame shown in the README
examples=(
  "1  burning_pinned_sheet     60"
  "7  melting_elastic_torus    24"
  "8  ice_cubes_hot_stream     60"
  "10 tori_on_hot_plate        22"
  "12 burning_prescored_sheet  84"
  "13 ice_cubes_floating       33"
  "14 burning_cloth_figure     96"
)
want=("$@")
for line in "${examples[@]}"; do
  read -r fig scene show <<<"$line"
  if [ ${#want[@]} -gt 0 ] && [[ ! " ${want[*]} " == *" $scene "* ]]; then continue; fi
  dir=$OUT/$scene
  start=$(date +%s)
  echo "== Fig. $fig: $scene" >&2
  "$BIN" run "scenes/paper/$scene.json" --out "$dir" --quiet
  "$BIN" preview "$dir" --no-movie 2>/dev/null
  cp "$dir/preview/$(printf %04d "$show").png" "$IMG/paper_$scene.png"
  echo "   baked and previewed in $(( $(date +%s) - start )) s" >&2
done
echo "pictures in $IMG/paper_*.png, bakes in $OUT" >&2

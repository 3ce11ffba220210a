#!/usr/bin/env bash
# Regenerates the README's pictures (docs/images/*.png) from bakes of shipped scenes: every picture in
# the README comes from here, none is drawn by hand. A few minutes on 2 cores, then scripts/paper.sh for the
# paper's examples (about 15 more).
#   bash scripts/readme_images.sh            (after a build: build/engine/meltburn)
# MELTBURN=path/to/meltburn and OUT=dir override the binary and the bake directory.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${MELTBURN:-build/engine/meltburn}
OUT=${OUT:-out/readme}
IMG=docs/images
[ -x "$BIN" ] || { echo "readme_images: $BIN not built (cmake --build build)" >&2; exit 1; }
mkdir -p "$IMG"

# scene, frames to bake, frame to show, every Nth frame on its contact sheet (0: no sheet in the README)
bake() {
  local scene=$1 frames=$2 show=$3 every=$4
  local dir=$OUT/$scene
  echo "== $scene: $frames frames" >&2
  "$BIN" run "scenes/$scene.json" --out "$dir" --frames "$frames" --quiet
  "$BIN" preview "$dir" --every "$((every > 0 ? every : 1))" --no-movie 2>/dev/null
  cp "$dir/preview/$(printf %04d "$show").png" "$IMG/preview_$scene.png"
  if [ "$every" -gt 0 ]; then cp "$dir/preview/sheet.png" "$IMG/sheet_$scene.png"; fi
}

bake smoke_plume 48 48 8
bake fire_burner 48 36 0
bake dam_break 24 16 0
MELTBURN=$BIN OUT=out/paper bash scripts/paper.sh
"$BIN" plot out/paper/melting_elastic_torus --out "$IMG/plot_melting_elastic_torus.png" 2>/dev/null
echo "pictures in $IMG" >&2

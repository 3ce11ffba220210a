#!/usr/bin/env bash
# Soak test of kill -9 and --resume (issue 17; not run in CI: it takes as long as two bakes).
#
# Bakes a small dam break once without interruption, then bakes it again killed with SIGKILL at random
# moments and resumed after each kill. The kill moments are spread over the whole bake: a random frame
# for each kill (sorted), and a random delay within that frame, so kills land in the solve, in the frame's
# writes and in a resume's start-up alike. It passes when the interrupted bake's state_hash equals the
# uninterrupted one's at every frame, no temporary file is left behind and the checkpoints are bounded by
# keep_checkpoints (keep + 1 at a kill moment: the new checkpoint is written before the oldest goes).
#
#   bash scripts/soak.sh [--frames N] [--kills K] [--resolution R] [--particles P] [--keep C]
#                        [--threads T] [--seed S] [--out DIR] [--bin PATH]
#
# Defaults: 1000 frames, 20 kills, 16 cells across (32 x 16 x 16), 8 particles per cell, keep 2, 1 thread,
# seed 17, DIR /tmp/meltburn_soak, PATH build/engine/meltburn. Exit 0 on a pass, 1 on a failure.
set -euo pipefail
cd "$(dirname "$0")/.."

frames=1000 kills=20 resolution=16 particles=8 keep=2 threads=1 seed=17
out=/tmp/meltburn_soak bin=build/engine/meltburn
while [ $# -gt 0 ]; do
  case "$1" in
    --frames) frames=$2; shift 2 ;;
    --kills) kills=$2; shift 2 ;;
    --resolution) resolution=$2; shift 2 ;;
    --particles) particles=$2; shift 2 ;;
    --keep) keep=$2; shift 2 ;;
    --threads) threads=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --bin) bin=$2; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "soak.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[ -x "$bin" ] || { echo "soak.sh: no meltburn binary at $bin (build it, or pass --bin)" >&2; exit 2; }
[ "$keep" -ge 1 ] || { echo "soak.sh: --keep must be at least 1 (0 keeps every checkpoint)" >&2; exit 2; }
RANDOM=$seed

mkdir -p "$out"
rm -rf "$out/reference" "$out/soak"
scene=$out/soak_dam.json
# The shipped dam break (scenes/dam_break.json) made small, with a checkpoint every frame.
cat > "$scene" <<EOF
{
  "name": "soak_dam",
  "fps": 24,
  "frames": $frames,
  "cfl": 1.0,
  "fluid": {
    "size": [2.0, 1.0, 1.0],
    "resolution": $resolution,
    "advection": "semi_lagrangian",
    "boundary": {"x-": "wall", "x+": "wall", "y-": "wall", "y+": "wall", "z-": "wall", "z+": "wall"}
  },
  "liquid": {
    "shape": {"type": "box", "center": [0.2, 0.2, 0.5], "size": [0.8, 0.8, 1.4]},
    "particles_per_cell": $particles
  },
  "output": {"vdb": true, "checkpoint_every": 1, "keep_checkpoints": $keep}
}
EOF

hashes() { sed -n 's/.*"state_hash":"\([0-9a-f]*\)".*/\1/p' "$1/stats.jsonl"; }
temporaries() { find "$1" -name '.*.tmp.*' 2>/dev/null | wc -l; }
checkpoints() { find "$1/checkpoints" -name 'state.*.h5' 2>/dev/null | wc -l; }
committed() { if [ -f "$1/last_frame" ]; then cat "$1/last_frame"; else echo 0; fi; }
now() { date +%s.%N; }
seconds() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

echo "soak: $frames frames of a ${resolution}-cell dam break, $kills kills, keep_checkpoints $keep, $threads thread(s), seed $seed"
t0=$(now)
"$bin" run "$scene" --out "$out/reference" --threads "$threads" --quiet
t1=$(now)
reference_s=$(seconds "$t0" "$t1")
frame_s=$(awk -v t="$reference_s" -v n="$frames" 'BEGIN { printf "%.4f", t / n }')
echo "soak: uninterrupted bake $reference_s s ($frame_s s/frame)"

# Kill targets: random frames in [0, frames - 1], sorted, so the kills cover the bake from start to end.
targets=$(for _ in $(seq 1 "$kills"); do echo $((RANDOM * 32768 + RANDOM)); done | awk -v n="$frames" '{ print $1 % n }' | sort -n)

soak=$out/soak
landed=0 max_checkpoints=0 mid_write=0
printf '%-5s %-7s %-10s %-12s %-11s\n' kill target committed checkpoints temporaries
t2=$(now)
for target in $targets; do
  "$bin" run "$scene" --out "$soak" --threads "$threads" --resume --quiet 2>>"$out/soak.err" &
  pid=$!
  while kill -0 "$pid" 2>/dev/null && [ "$(committed "$soak")" -lt "$target" ]; do sleep 0.01; done
  # A random moment within the next frame.
  sleep "$(awk -v r=$RANDOM -v f="$frame_s" 'BEGIN { printf "%.3f", r / 32768 * f }')"
  if ! kill -9 "$pid" 2>/dev/null; then
    wait "$pid" || true
    echo "soak: the bake finished before kill $((landed + 1)) (target frame $target)"
    break
  fi
  wait "$pid" 2>/dev/null || true
  landed=$((landed + 1))
  c=$(checkpoints "$soak") t=$(temporaries "$soak") f=$(committed "$soak")
  [ "$c" -gt "$max_checkpoints" ] && max_checkpoints=$c
  [ "$t" -gt 0 ] && mid_write=$((mid_write + 1))
  printf '%-5s %-7s %-10s %-12s %-11s\n' "$landed" "$target" "$f" "$c" "$t"
done
"$bin" run "$scene" --out "$soak" --threads "$threads" --resume --quiet 2>>"$out/soak.err"
t3=$(now)

ref_hashes=$(hashes "$out/reference")
soak_hashes=$(hashes "$soak")
final_ref=$(echo "$ref_hashes" | tail -n 1)
final_soak=$(echo "$soak_hashes" | tail -n 1)
left_tmp=$(temporaries "$soak")
left_ck=$(checkpoints "$soak")
fail=0
[ "$(echo "$soak_hashes" | wc -l)" -eq "$frames" ] || { echo "soak: FAIL: stats.jsonl has $(echo "$soak_hashes" | wc -l) lines, expected $frames"; fail=1; }
[ "$ref_hashes" = "$soak_hashes" ] || { echo "soak: FAIL: the per-frame hashes differ from the uninterrupted bake's"; fail=1; }
[ "$final_ref" = "$final_soak" ] || { echo "soak: FAIL: final hash $final_soak, uninterrupted $final_ref"; fail=1; }
[ "$left_tmp" -eq 0 ] || { echo "soak: FAIL: $left_tmp temporary file(s) left"; fail=1; }
[ "$left_ck" -le "$keep" ] || { echo "soak: FAIL: $left_ck checkpoints left, keep_checkpoints $keep"; fail=1; }
[ "$max_checkpoints" -le $((keep + 1)) ] || { echo "soak: FAIL: $max_checkpoints checkpoints at a kill moment"; fail=1; }
[ "$landed" -eq "$kills" ] || { echo "soak: FAIL: only $landed of $kills kills landed before the bake finished"; fail=1; }

echo "soak: kills landed $landed of $kills (of which $mid_write left a temporary behind, swept by the next resume)"
echo "soak: interrupted bake $(seconds "$t2" "$t3") s, uninterrupted $reference_s s"
echo "soak: final hash $final_soak, uninterrupted $final_ref; per-frame hashes $( [ "$ref_hashes" = "$soak_hashes" ] && echo equal || echo DIFFERENT ) over $frames frames"
echo "soak: temporaries left $left_tmp; checkpoints left $left_ck (most at a kill moment $max_checkpoints, keep_checkpoints $keep)"
if [ "$fail" -eq 0 ]; then echo "soak: PASS"; else echo "soak: FAIL (stderr of the runs: $out/soak.err)"; fi
exit "$fail"

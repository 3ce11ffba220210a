#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz/, clang, MELTBURN_FUZZ=ON, in build-fuzz/) and runs each on its
# corpus (issue 17). CI runs it as is: every target for 60 s.
#
#   bash scripts/fuzz.sh [--time S] [--runs N] [--seed K] [TARGET...]   TARGET: scene, obj, checkpoint (default all)
#
# --time S: stop each target after S seconds (default 60); --runs N: after N inputs instead (0: no limit).
# --seed K: libFuzzer's random seed (default 0: a new one each run). CI passes a fixed seed, so that from
# its clean corpus it tries the same inputs every run and a red run means a change broke something, not a
# lucky draw: docs/HARDENING.md keeps an open HDF5 input that a long unseeded campaign reaches.
# A target's seeds are tests/fuzz/corpus/TARGET/ and the inputs it once stopped on,
# tests/fuzz/regressions/TARGET/; what it finds new goes to build-fuzz/corpus/TARGET/ (kept between runs,
# not in git), a failing input to build-fuzz/artifacts/. The readers take files, so each input is written
# to a temporary file in /dev/shm first (tests/fuzz/fuzz_file.h). An input that takes over 10 s is a hang
# (30 s for scenes: a mesh shape at the loader's cap of 1.5e8 cells takes 9.5 s in this build, all of it
# OpenVDB's meshing and the dense copy, bounded work, not a hang), over 2 GiB of memory an OOM; leaks are
# failures (tests/sanitize/asan.supp and lsan.supp list HDF5's own faults, with why).
# Exit status: 0 when every target ran clean, 1 when one found something (its artifact is named).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
seconds=60 runs=0 seed=0 targets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --time) seconds=$2; shift 2 ;;
    --runs) runs=$2; seconds=0; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    -h|--help) sed -n '2,18p' "$0"; exit 0 ;;
    scene|obj|checkpoint) targets+=("$1"); shift ;;
    *) echo "fuzz.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[ ${#targets[@]} -gt 0 ] || targets=(scene obj checkpoint)

CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
  -DCMAKE_BUILD_TYPE=Release -DMELTBURN_FUZZ=ON -DMELTBURN_SANITIZE= -DMELTBURN_BUILD_TESTS=OFF \
  -DMELTBURN_BUILD_BENCH=OFF >/dev/null
cmake --build build-fuzz -j"${JOBS:-$(nproc)}" --target "${targets[@]/%/_fuzz}"

# As in scripts/sanitize.sh: a malloc too large to serve returns NULL, as glibc's does, so HDF5 reports a
# corrupt header's size as an error instead of ASan aborting (operator new still reports).
export ASAN_OPTIONS="allocator_may_return_null=1:suppressions=$root/tests/sanitize/asan.supp"
export LSAN_OPTIONS="suppressions=$root/tests/sanitize/lsan.supp:print_suppressions=0"
mkdir -p build-fuzz/artifacts
status=0
for t in "${targets[@]}"; do
  mkdir -p "build-fuzz/corpus/$t"
  seeds=("$root/tests/fuzz/corpus/$t")
  [ -d "$root/tests/fuzz/regressions/$t" ] && seeds+=("$root/tests/fuzz/regressions/$t")
  extra=()
  [ -f "$root/tests/fuzz/$t.dict" ] && extra+=("-dict=$root/tests/fuzz/$t.dict")
  # Paths are absolute: scene_fuzz changes directory to scenes/ before libFuzzer reads its arguments.
  timeout=10
  [ "$t" = scene ] && timeout=30
  if build-fuzz/tests/fuzz/${t}_fuzz -max_total_time="$seconds" -runs="$([ "$runs" -gt 0 ] && echo "$runs" || echo -1)" \
      -timeout="$timeout" -rss_limit_mb=2048 -seed="$seed" -print_final_stats=1 "${extra[@]}" \
      -artifact_prefix="$root/build-fuzz/artifacts/$t-" "$root/build-fuzz/corpus/$t" "${seeds[@]}" \
      > "build-fuzz/$t.log" 2>&1; then
    echo "fuzz.sh: $t: clean, $(sed -n 's/^stat::number_of_executed_units: *//p' "build-fuzz/$t.log") inputs in $(sed -n 's/^stat::average_exec_per_sec: *//p' "build-fuzz/$t.log") exec/s"
  else
    status=1
    echo "fuzz.sh: $t: FAILED (build-fuzz/$t.log):" >&2
    grep -E "ERROR|SUMMARY|Test unit written" "build-fuzz/$t.log" >&2 || tail -20 "build-fuzz/$t.log" >&2
  fi
done
exit "$status"

#!/usr/bin/env bash
# The sanitizer passes (issue 17), each in its own build folder, built with clang:
#
#   bash scripts/sanitize.sh [asan] [asan-full] [tsan]        (default: asan tsan)
#
# asan:      build-asan-ci, ASan + UBSan (UB aborts the test) without UBSan's alignment, null, object-size
#            and pointer-overflow checks, then the tests labelled `fast` (tests/slow_tests.txt lists the
#            others). CI runs this pass after the normal suite. The four checks left out made the Eigen-heavy
#            dynamics tests 15 times slower (Cloth.FoldedSheetUnfolds: 9.7 s of CPU with them, 0.6 s without,
#            0.5 s with ASan alone), and what they guard ASan also reports at the access: a null or
#            misaligned dereference as SEGV, an out-of-bounds object access as an overflow.
# asan-full: build-asan, ASan + every UBSan check, the same tests; not in CI (docs/HARDENING.md has its
#            findings and times).
# tsan:      build-tsan, MELTBURN_SANITIZE=thread, the engine, the command and every test program holding a
#            test labelled `threads` (CMake's meltburn_threads_tests), then those tests: the schedule's, the
#            determinism ones and every test that compares one and two threads (tests/CMakeLists.txt).
# All build the engine, the command and the tests (no benchmarks) with clang at -O1 with line tables
# (CMakeLists.txt): on these 2-core machines g++ took about five times as long per instrumented file.
# JOBS (default: the core count) sets the build's and ctest's parallelism. Exit status: that of the first
# pass that fails.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${JOBS:-$(nproc)}
passes=("$@")
[ ${#passes[@]} -gt 0 ] || passes=(asan tsan)
ci_skip=alignment,null,object-size,pointer-overflow

# allocator_may_return_null: a malloc too large to serve returns NULL as glibc's does, so the libraries
#   that check for it (HDF5 on a corrupt header's size) report an error instead of ASan aborting; C++
#   operator new still reports, so our own allocations are checked as before.
# detect_leaks; the suppressions of tests/sanitize/asan.supp and lsan.supp, each with its reason.
export ASAN_OPTIONS="allocator_may_return_null=1:detect_leaks=1:strict_string_checks=1:check_initialization_order=1:suppressions=$PWD/tests/sanitize/asan.supp"
export LSAN_OPTIONS="suppressions=$PWD/tests/sanitize/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
# Debian's libtbb is not built with TSan, so its synchronization is invisible: the orders TBB guarantees to
# our code are annotated in engine/core/parallel.h and schedule.cpp, OpenVDB's loops and TBB's sort run on
# one thread in TSan builds (serialUnderTsan), and the reports on TBB's own task and graph objects are
# suppressed in tests/sanitize/tsan.supp, one reason per entry (docs/HARDENING.md has what each matched).
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1"
[ -f tests/sanitize/tsan.supp ] && TSAN_OPTIONS="suppressions=$PWD/tests/sanitize/tsan.supp:$TSAN_OPTIONS"

configure() {  # configure DIR SANITIZERS SKIPPED-CHECKS
  cmake -S . -B "$1" -G Ninja -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=Release \
    -DMELTBURN_SANITIZE="$2" -DMELTBURN_SANITIZE_SKIP="$3" -DMELTBURN_BUILD_TESTS=ON -DMELTBURN_BUILD_BENCH=OFF \
    -DMELTBURN_FUZZ=OFF >/dev/null
}

run_ctest() {  # run_ctest DIR LABEL
  local count
  count=$(ctest --test-dir "$1" -N -L "$2" | sed -n 's/^Total Tests: //p')
  if [ -z "$count" ] || [ "$count" -eq 0 ]; then
    echo "sanitize.sh: no tests labelled $2 in $1" >&2
    return 1
  fi
  ctest --test-dir "$1" -L "$2" --output-on-failure -j"$jobs"
}

for pass in "${passes[@]}"; do
  start=$(date +%s)
  case "$pass" in
    asan|asan-full)
      dir=build-asan-ci skip=$ci_skip
      [ "$pass" = asan-full ] && dir=build-asan skip=
      configure "$dir" address,undefined "$skip"
      cmake --build "$dir" -j"$jobs"
      built=$(date +%s)
      run_ctest "$dir" fast
      ;;
    tsan)
      configure build-tsan thread ""
      cmake --build build-tsan -j"$jobs" --target meltburn meltburn_threads_tests
      built=$(date +%s)
      run_ctest build-tsan threads
      ;;
    *) echo "sanitize.sh: unknown pass '$pass' (asan, asan-full or tsan)" >&2; exit 2 ;;
  esac
  echo "sanitize.sh: $pass passed: build $((built - start)) s, tests $(($(date +%s) - built)) s"
done

#!/usr/bin/env bash
# Installs the packages, builds Release with the tests (the Python module's too) and runs the whole suite
# through ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DMELTBURN_BUILD_TESTS=ON -DMELTBURN_BUILD_BENCH=ON -DMELTBURN_BUILD_PYTHON=ON
cmake --build build -j"$(nproc)"
# ctest exits 0 when it finds no test (a cache configured with tests off): count them and fail then.
count=$(ctest --test-dir build -N | sed -n 's/^Total Tests: //p')
if [ -z "$count" ] || [ "$count" -eq 0 ]; then
  echo "no tests found in build/ (was it configured with MELTBURN_BUILD_TESTS=OFF?)" >&2
  exit 1
fi
ctest --test-dir build --output-on-failure -j"$(nproc)"

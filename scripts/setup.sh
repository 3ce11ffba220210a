#!/usr/bin/env bash
# Installs everything meltburn needs from Debian 12 packages (run as root).
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends \
  build-essential cmake ninja-build pkg-config \
  libeigen3-dev libtbb-dev libopenvdb-dev libboost-iostreams-dev libhdf5-dev \
  libsuitesparse-dev libopenblas-dev nlohmann-json3-dev libcli11-dev \
  libgtest-dev libgmock-dev googletest libbenchmark-dev \
  libpng-dev libembree-dev clang-14 clang libclang-rt-14-dev \
  pybind11-dev python3-dev python3-numpy python3-pytest python3-matplotlib >/dev/null
# clang and its compiler-rt (ASan, UBSan, TSan and libFuzzer runtimes) are for scripts/sanitize.sh and
# scripts/fuzz.sh; the normal build uses g++. pybind11, python3's headers, numpy and pytest build and test
# the Python module (python/, tests/python/); matplotlib draws the plot of examples/python/. Optional, not
# installed here: ffmpeg (the preview's movie.mp4) and blender (scripts/blender_import.py and its test,
# skipped where blender is absent).

cmake_minimum_required(VERSION 3.20)
# C is enabled because FindHDF5 needs it.
project(meltburn VERSION 0.1.0 LANGUAGES C CXX)

option(MELTBURN_BUILD_TESTS "Build the GoogleTest suite" ON)
option(MELTBURN_BUILD_BENCH "Build the Google Benchmark programs" ON)
set(MELTBURN_SANITIZE "" CACHE STRING
  "Sanitizers for the engine, tests and tools, as -fsanitize takes them: address,undefined or thread (empty: none)")
set(MELTBURN_SANITIZE_SKIP "" CACHE STRING
  "Checks of MELTBURN_SANITIZE to leave out, as -fno-sanitize takes them (scripts/sanitize.sh says which and why)")
option(MELTBURN_FUZZ "Build the libFuzzer targets of tests/fuzz (clang only; scripts/fuzz.sh)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# No -ffast-math: determinism and NaN detection rely on IEEE semantics.
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")

# Set before any target so the engine, the command, the tests and the benchmarks are all instrumented: a
# sanitizer sees only the code compiled with it.
if(MELTBURN_SANITIZE)
  set(MELTBURN_SANITIZE_FLAGS -fsanitize=${MELTBURN_SANITIZE} -fno-omit-frame-pointer)
  if(MELTBURN_SANITIZE MATCHES "undefined")
    # UBSan only prints and carries on by default; a test must fail on undefined behaviour.
    list(APPEND MELTBURN_SANITIZE_FLAGS -fno-sanitize-recover=undefined)
    if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
      # Third-party code it must not instrument, each with its reason (UBSan cannot suppress at run time
      # what -fno-sanitize-recover makes fatal).
      list(APPEND MELTBURN_SANITIZE_FLAGS -fsanitize-ignorelist=${PROJECT_SOURCE_DIR}/tests/sanitize/ubsan_ignorelist.txt)
    endif()
  endif()
  # -O1 with line tables: reports name the line, and the instrumented suite builds and runs in CI's time.
  set(CMAKE_CXX_FLAGS_RELEASE "-O1 -g1 -DNDEBUG")
  if(MELTBURN_SANITIZE_SKIP)
    list(APPEND MELTBURN_SANITIZE_FLAGS -fno-sanitize=${MELTBURN_SANITIZE_SKIP})
  endif()
  add_compile_options(${MELTBURN_SANITIZE_FLAGS})
  add_link_options(${MELTBURN_SANITIZE_FLAGS})
endif()

include(GNUInstallDirs)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(TBB REQUIRED CONFIG)
list(APPEND CMAKE_MODULE_PATH /usr/lib/x86_64-linux-gnu/cmake/OpenVDB)
find_package(OpenVDB REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3.11 REQUIRED)
# The preview: PNG files (libpng-dev) and ray tracing of the solids' triangles (libembree-dev).
find_package(PNG REQUIRED)
find_package(embree 3 REQUIRED CONFIG)
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)

add_subdirectory(engine)

# The Python module (python/), built where Debian's python3 and pybind11 are found. Not under the
# sanitizers: the uninstrumented python3 cannot load an instrumented module, so its tests could not run.
if(NOT MELTBURN_SANITIZE)
  # The python3 first on PATH may be another build that sees none of Debian's packages (numpy, pytest).
  if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The python3 the module is built for")
  endif()
  find_package(Python3 COMPONENTS Interpreter Development.Module)
  if(Python3_FOUND)
    find_package(pybind11 2.10 CONFIG QUIET)
  endif()
endif()
option(MELTBURN_BUILD_PYTHON "Build the Python module (pybind11)" ${pybind11_FOUND})
if(MELTBURN_BUILD_PYTHON AND MELTBURN_SANITIZE)
  message(STATUS "MELTBURN_SANITIZE is set: the Python module is not built")
elseif(MELTBURN_BUILD_PYTHON)
  if(NOT pybind11_FOUND)
    message(FATAL_ERROR "MELTBURN_BUILD_PYTHON is ON but pybind11 or python3's headers were not found (pybind11-dev, python3-dev)")
  endif()
  add_subdirectory(python)
endif()

if(MELTBURN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MELTBURN_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(MELTBURN_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

# libFuzzer targets (MELTBURN_FUZZ=ON, clang; scripts/fuzz.sh builds and runs them in build-fuzz/).
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "MELTBURN_FUZZ needs clang's libFuzzer: configure a separate build folder with CC=clang CXX=clang++")
endif()
if(MELTBURN_SANITIZE)
  message(FATAL_ERROR "MELTBURN_FUZZ sets its own sanitizers (address, undefined): leave MELTBURN_SANITIZE empty")
endif()

# The readers of bytes we did not write, and what they need, compiled again with coverage and ASan/UBSan
# rather than linked from meltburn_engine: the fuzzer only steers by code that carries its coverage
# instrumentation, and this is a minute's compile where the whole engine is many. A reader that starts
# to use another engine file needs it added here (the link says which).
# coverage_ignore.txt lists the per-cell loops whose coverage hooks only slow the fuzzer down (with why).
set(MELTBURN_FUZZ_INSTRUMENT -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
  -fsanitize-coverage-ignorelist=${CMAKE_CURRENT_SOURCE_DIR}/coverage_ignore.txt
  -fno-omit-frame-pointer -gline-tables-only)
add_library(meltburn_fuzz_readers STATIC
  ${PROJECT_SOURCE_DIR}/engine/scene/scene_json.cpp
  ${PROJECT_SOURCE_DIR}/engine/scene/scene_def.cpp
  ${PROJECT_SOURCE_DIR}/engine/levelset/shape.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/mesh_to_levelset.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/atomic_file.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/checkpoint.cpp
  ${PROJECT_SOURCE_DIR}/engine/io/state_archive.cpp)
target_include_directories(meltburn_fuzz_readers PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(meltburn_fuzz_readers
  PUBLIC TBB::tbb Eigen3::Eigen
  PRIVATE OpenVDB::openvdb hdf5::hdf5 nlohmann_json::nlohmann_json)
target_compile_options(meltburn_fuzz_readers PRIVATE ${MELTBURN_FUZZ_INSTRUMENT})

foreach(target scene_fuzz obj_fuzz checkpoint_fuzz)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE meltburn_fuzz_readers)
  target_compile_options(${target} PRIVATE ${MELTBURN_FUZZ_INSTRUMENT})
  target_link_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
target_compile_definitions(scene_fuzz PRIVATE MELTBURN_SCENES_DIR="${PROJECT_SOURCE_DIR}/scenes")

find_package(GTest REQUIRED)
include(GoogleTest)
# The tests labelled `threads` (below): those that compare one and two threads or run systems concurrently.
set(MELTBURN_THREADS_REGEX
    "OneAndTwoThreads|ThreadIndependent|Concurrently|IsDeterministicAndResumes|^Schedule\\.|^Determinism\\.")
# One executable per test file (tests/<folder>/<name>_test.cpp), so a system's tests build and run alone.
# meltburn_threads_tests builds those with a `threads` test (a TEST or TEST_F whose Suite.Name matches), so
# that the ThreadSanitizer pass builds exactly the programs it runs.
add_custom_target(meltburn_threads_tests)
file(GLOB_RECURSE MELTBURN_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(src ${MELTBURN_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE meltburn_engine GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)
  target_compile_definitions(${name} PRIVATE
    MELTBURN_SOURCE_DIR="${PROJECT_SOURCE_DIR}" MELTBURN_CLI="$<TARGET_FILE:meltburn>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
  list(APPEND MELTBURN_TEST_TARGETS ${name})
  # Reading the file makes it a configure input: a test added to it reaches the target on the next build.
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${src})
  file(STRINGS ${src} declared REGEX "^TEST(_F)?\\([A-Za-z0-9_]+, *[A-Za-z0-9_]+\\)")
  foreach(line IN LISTS declared)
    string(REGEX REPLACE "^TEST(_F)?\\(([A-Za-z0-9_]+), *([A-Za-z0-9_]+)\\).*" "\\2.\\3" test "${line}")
    if(test MATCHES "${MELTBURN_THREADS_REGEX}")
      add_dependencies(meltburn_threads_tests ${name})
      break()
    endif()
  endforeach()
endforeach()
# The checkpoint tests craft HDF5 files our writer never makes (consistent metadata, impossible claims).
target_link_libraries(checkpoint_test PRIVATE hdf5::hdf5)

# Labels. gtest_discover_tests names its tests only when ctest runs (each executable lists them into an
# include file, which sets <target>_TESTS), so the labels are set by one more include file read after all
# of those: `fast` for every test not in slow_tests.txt, `threads` for those that compare one and two
# threads or run systems concurrently (the ThreadSanitizer pass of scripts/sanitize.sh runs -L threads).
set(MELTBURN_LABELS_FILE ${CMAKE_CURRENT_BINARY_DIR}/meltburn_labels.cmake)
file(WRITE ${MELTBURN_LABELS_FILE} "
file(STRINGS [[${CMAKE_CURRENT_SOURCE_DIR}/slow_tests.txt]] slow REGEX \"^[^#]\")
foreach(target IN ITEMS ${MELTBURN_TEST_TARGETS})
  foreach(test IN LISTS \${target}_TESTS)
    set(labels)
    list(FIND slow \"\${test}\" at)  # not IN_LIST: ctest reads this file under CMake's oldest policies
    if(at EQUAL -1)
      list(APPEND labels fast)
    endif()
    if(test MATCHES [[${MELTBURN_THREADS_REGEX}]])
      list(APPEND labels threads)
    endif()
    if(labels)
      set_tests_properties(\"\${test}\" PROPERTIES LABELS \"\${labels}\")
    endif()
  endforeach()
endforeach()
")
set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${MELTBURN_LABELS_FILE})

# The find_package(meltburn) consumer: needs the engine and the command built first (and the Python module,
# when it is built: it must import from the prefix alone).
set(install_python)
if(TARGET meltburn_python)
  set(install_python -DPYTHON=${Python3_EXECUTABLE} -DPYTHON_DIR=${MELTBURN_PYTHON_INSTALL_DIR})
endif()
add_test(NAME install_consumer
  COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/install/consumer
          -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/install_consumer ${install_python}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/install/consumer_test.cmake)
set_tests_properties(install_consumer PROPERTIES TIMEOUT 600)

# The Python module's tests (tests/python/test_*.py), one ctest per file, run by Debian's python3 with
# pytest and the module built into build/python/. They take seconds each, so they are `fast` too; the
# sanitizer builds do not build the module, so they never meet them.
if(TARGET meltburn_python)
  file(GLOB MELTBURN_PYTHON_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/test_*.py)
  foreach(file ${MELTBURN_PYTHON_TESTS})
    get_filename_component(name ${file} NAME_WE)
    # No cache or bytecode written into the source tree.
    add_test(NAME python.${name} COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${file})
    list(APPEND MELTBURN_PYTHON_TEST_NAMES python.${name})
  endforeach()
  # test_example.py runs examples/python/ as a user does, so that they keep working.
  set_tests_properties(${MELTBURN_PYTHON_TEST_NAMES} PROPERTIES LABELS "python;fast"
    TIMEOUT 300 ENVIRONMENT
    "PYTHONPATH=$<TARGET_FILE_DIR:meltburn_python>;PYTHONDONTWRITEBYTECODE=1;MELTBURN_CLI=$<TARGET_FILE:meltburn>;MELTBURN_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endif()

# The `meltburn` Python module: one source file over the engine's public headers (no OpenVDB or HDF5), so
# it adds one translation unit to the build. NO_EXTRAS: no link-time optimisation, which would relink the
# engine's code into the module for little gain.
pybind11_add_module(meltburn_python MODULE NO_EXTRAS ${CMAKE_CURRENT_SOURCE_DIR}/meltburn_module.cpp)
# Named `meltburn` for `import meltburn`, in build/python/ so that PYTHONPATH=build/python finds it (the
# command of the same name lives in build/engine/).
set_target_properties(meltburn_python PROPERTIES OUTPUT_NAME meltburn
  LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/python)
target_link_libraries(meltburn_python PRIVATE meltburn_engine nlohmann_json::nlohmann_json)
target_compile_options(meltburn_python PRIVATE -Wall -Wextra)
target_compile_definitions(meltburn_python PRIVATE MELTBURN_VERSION="${PROJECT_VERSION}")

# Where Debian's python3 looks: /usr/lib/python3/dist-packages for the prefix /usr (Python3_SITEARCH),
# PREFIX/lib/python3.X/dist-packages otherwise (/usr/local's is on its sys.path; for another prefix, add it
# to PYTHONPATH). Relative, so that `cmake --install build --prefix P` stays inside P.
if(CMAKE_INSTALL_PREFIX STREQUAL "/usr")
  file(RELATIVE_PATH default_dir /usr ${Python3_SITEARCH})
else()
  set(default_dir lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/dist-packages)
endif()
set(MELTBURN_PYTHON_INSTALL_DIR ${default_dir} CACHE STRING
  "Where cmake --install puts the Python module, relative to the install prefix")
# The installed module finds libmeltburn.so relative to itself, wherever the prefix is.
file(RELATIVE_PATH to_lib /p/${MELTBURN_PYTHON_INSTALL_DIR} /p/${CMAKE_INSTALL_LIBDIR})
set_target_properties(meltburn_python PROPERTIES INSTALL_RPATH "$ORIGIN/${to_lib}")
install(TARGETS meltburn_python LIBRARY DESTINATION ${MELTBURN_PYTHON_INSTALL_DIR})

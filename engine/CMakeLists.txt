# The engine is one shared library. OpenVDB, HDF5, CHOLMOD, libpng and Embree are private dependencies:
# only engine/io/*.cpp, engine/solve/cholmod*.cpp and engine/render/surface_scene.cpp include their
# headers, so a host that links meltburn::engine never sees them. Only HDF5's C library: its C++ library,
# once loaded, calls H5close from its own static destructor, and that exit-time close of a file whose close
# failed (a full disk) crashed the process (H5F__close_cb) after a checkpoint write had already failed
# cleanly.
file(GLOB_RECURSE MELTBURN_ENGINE_SOURCES CONFIGURE_DEPENDS
  ${PROJECT_SOURCE_DIR}/engine/*.cpp
  ${PROJECT_SOURCE_DIR}/systems/*.cpp)
list(FILTER MELTBURN_ENGINE_SOURCES EXCLUDE REGEX ".*/engine/cli/.*")

add_library(meltburn_engine SHARED ${MELTBURN_ENGINE_SOURCES})
add_library(meltburn::engine ALIAS meltburn_engine)
set_target_properties(meltburn_engine PROPERTIES OUTPUT_NAME meltburn EXPORT_NAME engine)
target_include_directories(meltburn_engine PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/meltburn>)
target_link_libraries(meltburn_engine
  PUBLIC TBB::tbb Eigen3::Eigen
  PRIVATE OpenVDB::openvdb hdf5::hdf5 nlohmann_json::nlohmann_json
          ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY} PNG::PNG embree)
target_include_directories(meltburn_engine PRIVATE ${CHOLMOD_INCLUDE_DIR})
target_compile_options(meltburn_engine PRIVATE -Wall -Wextra)

add_executable(meltburn ${PROJECT_SOURCE_DIR}/engine/cli/main.cpp)
target_link_libraries(meltburn PRIVATE meltburn_engine nlohmann_json::nlohmann_json)

include(CMakePackageConfigHelpers)
install(TARGETS meltburn_engine EXPORT meltburnTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS meltburn RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# Public headers only: engine/io and the CHOLMOD wrapper keep their third-party includes in .cpp files.
foreach(dir engine components systems)
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/${dir}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/meltburn/${dir}
    FILES_MATCHING PATTERN "*.h")
endforeach()
install(EXPORT meltburnTargets NAMESPACE meltburn:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/meltburn)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/meltburnConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/meltburnConfig.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/meltburn)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/meltburnConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/meltburnConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/meltburnConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/meltburn)

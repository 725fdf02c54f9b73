cmake_minimum_required(VERSION 3.25)
project(psys VERSION 0.1.0 DESCRIPTION "Data-oriented 2D particle and mass-spring simulation" LANGUAGES CXX)

# Release by default: every user of psys is timing something.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

set(PSYS_IS_TOP_LEVEL ${PROJECT_IS_TOP_LEVEL})
option(PSYS_NATIVE "Compile for this machine's CPU (-march=native)" OFF)
set(PSYS_SANITIZE "" CACHE STRING "Sanitizers for every psys target (-fsanitize=...), e.g. address,undefined or thread")
option(PSYS_BUILD_TOOLS "Build the psys command-line program" ${PSYS_IS_TOP_LEVEL})
option(PSYS_BUILD_TESTS "Build the test suite" ${PSYS_IS_TOP_LEVEL})
option(PSYS_BUILD_BENCH "Build the benchmarks" ${PSYS_IS_TOP_LEVEL})
option(PSYS_INSTALL "Generate install rules" ${PSYS_IS_TOP_LEVEL})
option(PSYS_UNITY_BUILD "Compile the tools', tests' and Python module's sources as a few combined units (psys_unity_build)" ON)

list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(PsysWarnings)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(TBB REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(ZLIB REQUIRED)

add_subdirectory(engine)

if(PSYS_BUILD_TOOLS)
  find_package(CLI11 2 REQUIRED)
  add_subdirectory(tools)
endif()

# The Python module (python/, `import psys`): built when pybind11 and Python 3's
# headers are found, never in the sanitizer builds (the interpreter and NumPy are
# not instrumented). python/CMakeLists.txt sets PSYS_PYTHON_MODULE_BUILT.
option(PSYS_BUILD_PYTHON "Build the Python module psys when pybind11 and Python 3 are found" ${PSYS_IS_TOP_LEVEL})
set(PSYS_PYTHON_MODULE_BUILT OFF)
if(PSYS_BUILD_PYTHON AND PSYS_SANITIZE)
  message(STATUS "psys: the Python module is not built with PSYS_SANITIZE (${PSYS_SANITIZE})")
elseif(PSYS_BUILD_PYTHON)
  add_subdirectory(python)
else()
  message(STATUS "psys: the Python module is not built (PSYS_BUILD_PYTHON=OFF)")
endif()

if(PSYS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

option(PSYS_FUZZ "Build the libFuzzer targets (clang)" OFF)
if(PSYS_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

if(PSYS_BUILD_BENCH)
  add_subdirectory(bench)
endif()

if(PSYS_INSTALL)
  include(GNUInstallDirs)
  include(CMakePackageConfigHelpers)
  install(TARGETS psys_engine EXPORT psysTargets
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
          LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
          INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(DIRECTORY engine/include/psys DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(EXPORT psysTargets NAMESPACE psys:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/psys)
  configure_package_config_file(cmake/psysConfig.cmake.in ${PROJECT_BINARY_DIR}/psysConfig.cmake
                                INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/psys)
  write_basic_package_version_file(${PROJECT_BINARY_DIR}/psysConfigVersion.cmake COMPATIBILITY SameMinorVersion)
  install(FILES ${PROJECT_BINARY_DIR}/psysConfig.cmake ${PROJECT_BINARY_DIR}/psysConfigVersion.cmake
          DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/psys)
  if(PSYS_BUILD_TOOLS)
    install(TARGETS psys RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endif()
endif()

# The Python module psys (pybind11): python/src (the C++ bindings, built as
# psys/_psys*.so) and python/psys (the Python part). Both land in
# <build>/python/psys, so that PYTHONPATH=<build>/python imports the build tree;
# `cmake --install` copies them to PSYS_PYTHON_INSTALL_DIR.
#
# Included from the top level when PSYS_BUILD_PYTHON is on and the build is not
# sanitized; returns quietly when pybind11 or Python's headers are missing.

# Debian's interpreter, the one python3-numpy, python3-pytest and
# python3-distributed are installed for, unless told another with
# -DPython_EXECUTABLE=...: a pyenv or conda python3 earlier on PATH would
# otherwise be found first, and have none of them.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python 3.8 COMPONENTS Interpreter Development.Module QUIET)
if(Python_FOUND)
  find_package(pybind11 2.6 CONFIG QUIET)
endif()
if(NOT (Python_FOUND AND pybind11_FOUND))
  message(STATUS "psys: the Python module is not built: pybind11 or Python 3's headers not found "
                 "(Debian: pybind11-dev python3-dev)")
  return()
endif()
message(STATUS "psys: the Python module is built for ${Python_EXECUTABLE} (Python ${Python_VERSION}, "
               "pybind11 ${pybind11_VERSION})")

# The engine is a static library linked into a shared object: position-independent
# code. -fno-semantic-interposition keeps GCC inlining the engine's own functions
# as it does without -fPIC (nothing interposes them: the library is static). The
# numbers do not change (-ffp-contract=off, same instructions otherwise), and the
# command line links the same objects, so psys.run and `psys run` agree bit for bit.
set_target_properties(psys_engine PROPERTIES POSITION_INDEPENDENT_CODE ON)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(psys_engine PRIVATE -fno-semantic-interposition)
endif()

# The command line's checks and reports (tools/cli/common.cmake: the same
# messages, the same summary), linked in: the same objects as the program's,
# position-independent, and hidden like the module's own code (not exported
# from it, and called directly, as without -fPIC). Without the program
# (PSYS_BUILD_TOOLS=OFF) the library is defined here.
if(NOT TARGET psys_cli_common)
  include(${PROJECT_SOURCE_DIR}/tools/cli/common.cmake)
endif()
set_target_properties(psys_cli_common PROPERTIES POSITION_INDEPENDENT_CODE ON CXX_VISIBILITY_PRESET hidden
                                                 VISIBILITY_INLINES_HIDDEN ON)

set(psys_python_dir ${PROJECT_BINARY_DIR}/python/psys)
# NO_EXTRAS: no link-time optimisation and no stripping (the engine is not LTO-built either).
pybind11_add_module(_psys MODULE NO_EXTRAS
  src/module.cpp
  src/scene_bindings.cpp
  src/simulation_bindings.cpp
  src/run.cpp
  src/accuracy_bindings.cpp
)
psys_target_defaults(_psys)
psys_unity_build(_psys 0)
set_target_properties(_psys PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${psys_python_dir}
                                       CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_include_directories(_psys PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_definitions(_psys PRIVATE PSYS_VERSION="${PROJECT_VERSION}")
target_link_libraries(_psys PRIVATE psys_cli_common psys::engine nlohmann_json::nlohmann_json ZLIB::ZLIB)

# The Python part, copied beside the extension (a change re-runs the configure step).
set(psys_python_files __init__.py _sweep.py _tables.py _psys.pyi py.typed)
foreach(f ${psys_python_files})
  configure_file(psys/${f} ${psys_python_dir}/${f} COPYONLY)
endforeach()

set(PSYS_PYTHON_MODULE_BUILT ON PARENT_SCOPE)
set(PSYS_PYTHON_EXECUTABLE ${Python_EXECUTABLE} PARENT_SCOPE)
set(PSYS_PYTHON_PATH ${PROJECT_BINARY_DIR}/python PARENT_SCOPE)

if(PSYS_INSTALL)
  # Where the interpreter looks for packages under CMAKE_INSTALL_PREFIX, relative
  # to it: lib/python3.X/dist-packages on Debian (/usr/local/lib/python3.X/dist-packages
  # with the default prefix), lib/python3.X/site-packages elsewhere.
  execute_process(
    COMMAND ${Python_EXECUTABLE} -c
            "import sysconfig; p = sysconfig.get_path('platlib', vars={'platbase': '/@', 'base': '/@'}); p = p[3:]; print(p[6:] if p.startswith('local/') else p)"
    OUTPUT_VARIABLE psys_python_site OUTPUT_STRIP_TRAILING_WHITESPACE)
  set(PSYS_PYTHON_INSTALL_DIR "${psys_python_site}" CACHE STRING
      "Where cmake --install puts the Python package psys (relative to CMAKE_INSTALL_PREFIX, or absolute)")
  install(TARGETS _psys LIBRARY DESTINATION ${PSYS_PYTHON_INSTALL_DIR}/psys)
  list(TRANSFORM psys_python_files PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/psys/ OUTPUT_VARIABLE psys_python_sources)
  install(FILES ${psys_python_sources} DESTINATION ${PSYS_PYTHON_INSTALL_DIR}/psys)
endif()

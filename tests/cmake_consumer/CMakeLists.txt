# A downstream project, as a user would write it. PSYS_MODE selects how it gets
# psys: find_package (an installed psys) or subdirectory (a source checkout).
cmake_minimum_required(VERSION 3.25)
project(psys_consumer LANGUAGES CXX)
set(PSYS_MODE "find_package" CACHE STRING "find_package or subdirectory")
if(PSYS_MODE STREQUAL "subdirectory")
  add_subdirectory(${PSYS_SOURCE_DIR} psys)
else()
  find_package(psys CONFIG REQUIRED)
endif()
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE psys::engine)

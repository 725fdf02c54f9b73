# The force kinds (one file each, forces/table.hpp) and their helpers: a new file is picked up here.
file(GLOB psys_force_kind_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/forces/*.cpp)
# The integrators (one file each, and the table in integrator.cpp): likewise.
file(GLOB psys_integrator_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/integrators/*.cpp)
add_library(psys_engine
  ${psys_force_kind_sources}
  src/grid.cpp
  src/force_system.cpp
  src/jacobian.cpp
  src/collisions_impulse.cpp
  ${psys_integrator_sources}
  src/implicit/system_matrix.cpp
  src/implicit/conjugate_gradient.cpp
  src/implicit/amg.cpp
  src/implicit/linear_solver.cpp
  src/block_csr.cpp
  src/scene.cpp
  src/toggles.cpp
  src/scene_json.cpp
  src/scene_validate.cpp
  src/presets.cpp
  src/simulation.cpp
  src/profile.cpp
  src/stability.cpp
  src/accuracy.cpp
  src/checkpoint.cpp
  src/thread_pinning.cpp
  src/atomic_file.cpp
)
add_library(psys::engine ALIAS psys_engine)
set_target_properties(psys_engine PROPERTIES EXPORT_NAME engine OUTPUT_NAME psys)
psys_target_defaults(psys_engine)
target_include_directories(psys_engine
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
# zlib: the checkpoints' CRC-32.
target_link_libraries(psys_engine PUBLIC Eigen3::Eigen TBB::tbb PRIVATE $<BUILD_INTERFACE:nlohmann_json::nlohmann_json> ZLIB::ZLIB)

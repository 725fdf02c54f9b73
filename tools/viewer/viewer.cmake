# psys view: the optional interactive viewer (GLFW + OpenGL 3.3 + Dear ImGui).
# Included from tools/CMakeLists.txt. Without its libraries psys still builds;
# `psys view` then says it was built without the viewer (exit 1). The engine and
# its tests never need them.
option(PSYS_VIEWER "Build the interactive viewer (psys view) when GLFW, OpenGL and Dear ImGui are found" ON)
set(psys_viewer_found OFF)
if(PSYS_VIEWER)
  find_package(glfw3 3.3 QUIET)
  set(OpenGL_GL_PREFERENCE GLVND)
  find_package(OpenGL QUIET)
  pkg_check_modules(IMGUI QUIET IMPORTED_TARGET imgui)
  if(glfw3_FOUND AND OPENGL_FOUND AND IMGUI_FOUND)
    set(psys_viewer_found ON)
  endif()
endif()
if(psys_viewer_found)
  message(STATUS "psys: the viewer (psys view) is built: GLFW ${glfw3_VERSION}, Dear ImGui ${IMGUI_VERSION}")
  target_sources(psys PRIVATE
    viewer/view_command.cpp
    viewer/viewer_app.cpp
    viewer/gl_renderer.cpp
    viewer/sim_worker.cpp
  )
  # ImGui's headers are not ours to keep warning-free: included as system headers.
  target_include_directories(psys SYSTEM PRIVATE ${IMGUI_INCLUDE_DIRS})
  target_link_libraries(psys PRIVATE glfw OpenGL::GL PkgConfig::IMGUI ${CMAKE_DL_LIBS})
else()
  if(PSYS_VIEWER)
    message(STATUS "psys: the viewer (psys view) is not built: GLFW 3.3, OpenGL or Dear ImGui not found "
                   "(Debian: libglfw3-dev libimgui-dev libgl-dev)")
  else()
    message(STATUS "psys: the viewer (psys view) is not built (PSYS_VIEWER=OFF)")
  endif()
  target_sources(psys PRIVATE viewer/view_unavailable.cpp)
endif()

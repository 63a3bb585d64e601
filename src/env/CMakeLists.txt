find_package(PkgConfig REQUIRED)
pkg_check_modules(EGL REQUIRED IMPORTED_TARGET egl)
find_library(MUJOCO_LIBRARY mujoco REQUIRED)
find_path(MUJOCO_INCLUDE_DIR mujoco/mujoco.h REQUIRED)

add_library(erlvlm_env STATIC
  env.cc
  metaworld/builtin_scenes.cc
  metaworld/drawer_open.cc
  metaworld/reward_utils.cc
  metaworld/sawyer_env.cc
  metaworld/scene_loader.cc
  metaworld/soccer.cc
  metaworld/sweep_into.cc
  rollout.cc
  render/renderer.cc)
target_include_directories(erlvlm_env PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include ${MUJOCO_INCLUDE_DIR}
                                      PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(erlvlm_env PUBLIC erlvlm_core ${MUJOCO_LIBRARY} PRIVATE PkgConfig::EGL)

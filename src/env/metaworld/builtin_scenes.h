#pragma once
// The project's own MJCF scenes for the three tasks: MetaWorld's body, joint, site and camera
// names, dimensions and start poses, with simple geometry (boxes, capsules, spheres) instead
// of meshes and no texture files, so they load on a fresh machine with nothing else.
#include <string>

namespace erlvlm::env::metaworld {

std::string builtin_drawer_scene();
std::string builtin_sweep_into_scene();
std::string builtin_soccer_scene();

}  // namespace erlvlm::env::metaworld

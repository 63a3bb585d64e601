#pragma once
// Headless rendering of a MuJoCo model through EGL, with no window.
//
// One EGL context serves the whole process (created on first use, kept until exit); each
// Renderer adds the per-model GPU resources (mjrContext) and a scene. Rendering is serialised
// by a process-wide lock, so envs on several threads may share the context.
#include <mujoco/mujoco.h>

#include <string>
#include <vector>

#include "erlvlm/core/image.h"

namespace erlvlm::env {

enum class RenderQuality {
  Fast,  // no shadows, no multisampling: ~10x cheaper on a CPU rasteriser
  Full,  // as the scene XML says (MetaWorld: shadows, 4x MSAA), matching the reference images
};

class Renderer {
 public:
  // Sets the model's offscreen size (and, in Fast mode, its multisampling) before creating
  // the GPU context, so it must get the model before any other renderer does.
  Renderer(mjModel* model, int width, int height, RenderQuality quality, const std::string& camera);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Renders `data` as it stands (kinematics must be current). Rows run top to bottom:
  // cameras whose up vector points down (ERL-VLM's sweep-into and soccer cameras) are
  // read in OpenGL row order, as ERL-VLM's images are; all others are flipped upright.
  Image render(const mjModel* model, mjData* data);

  int camera_id() const { return camera_id_; }

 private:
  int width_, height_, camera_id_;
  bool upside_down_camera_;
  mjvScene scene_;
  mjvOption option_;
  mjvCamera camera_;
  mjvPerturb perturb_;
  mjrContext context_;
  std::vector<unsigned char> buffer_;
};

// True when an EGL context can be created here (tests skip rendering otherwise).
bool rendering_available(std::string* why = nullptr);

}  // namespace erlvlm::env

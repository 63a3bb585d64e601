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

// What the renderer draws beyond lit geometry; each costs time on a CPU rasteriser.
struct RenderQuality {
  bool shadows = false;
  bool multisampling = false;  // the model's offsamples (MetaWorld: 4x)
  // Reflective planes make MuJoCo draw the whole scene once more, mirrored (bench_env's
  // BM_Render). The three tasks' cameras see no reflecting plane: their frames are the same
  // bytes without it (test RenderTest.FastDropsOnlyInvisibleReflections).
  bool reflections = false;

  // No shadows, multisampling or reflections: far cheaper than full on llvmpipe (BM_Render/fast, /full).
  static RenderQuality fast() { return {}; }
  // As the scene XML says (MetaWorld: shadows, 4x MSAA), matching the reference images.
  static RenderQuality full() { return {true, true, true}; }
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

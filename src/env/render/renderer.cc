#include "renderer.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>

#include <algorithm>
#include <cstring>
#include <mutex>

#include "erlvlm/core/error.h"

namespace erlvlm::env {
namespace {

std::mutex& render_mutex() {
  static std::mutex m;
  return m;
}

// The process's one EGL display and context, created on first use. Surfaceless Mesa first
// (CPU boxes), then the EGL device platform (headless NVIDIA), then the default display.
class EglContext {
 public:
  static EglContext& instance() {
    static EglContext context;
    return context;
  }
  bool ok() const { return context_ != EGL_NO_CONTEXT; }
  const std::string& error() const { return error_; }

  // Makes the context current on the calling thread (the caller holds render_mutex()).
  void make_current() {
    if (!ok()) throw Error("cannot render: " + error_);
    if (eglGetCurrentContext() != context_ &&
        !eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, context_))
      throw Error("cannot render: eglMakeCurrent failed (error 0x" + hex(eglGetError()) + ")");
  }
  // A context current on one thread cannot be made current on another: each use releases it,
  // so that any thread (a Python thread, a vector env's workers) may render next.
  void release() { eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT); }

 private:
  EglContext() {
    std::string tried;
    for (EGLDisplay display : candidate_displays(&tried)) {
      if (try_display(display)) return;
    }
    error_ = "no usable EGL display (tried " + tried + "); install libegl-mesa0 and libgl1-mesa-dri";
  }

  static std::string hex(EGLint code) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%x", static_cast<unsigned>(code));
    return buf;
  }

  static std::vector<EGLDisplay> candidate_displays(std::string* tried) {
    std::vector<EGLDisplay> displays;
    auto get_platform_display = reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(
        eglGetProcAddress("eglGetPlatformDisplayEXT"));
    if (get_platform_display) {
      *tried += "surfaceless";
      EGLDisplay d = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
      if (d != EGL_NO_DISPLAY) displays.push_back(d);
      auto query_devices =
          reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(eglGetProcAddress("eglQueryDevicesEXT"));
      if (query_devices) {
        *tried += ", device";
        EGLDeviceEXT devices[8];
        EGLint count = 0;
        if (query_devices(8, devices, &count)) {
          for (EGLint i = 0; i < count; ++i) {
            EGLDisplay dd = get_platform_display(EGL_PLATFORM_DEVICE_EXT, devices[i], nullptr);
            if (dd != EGL_NO_DISPLAY) displays.push_back(dd);
          }
        }
      }
    }
    *tried += tried->empty() ? "default" : ", default";
    EGLDisplay d = eglGetDisplay(EGL_DEFAULT_DISPLAY);
    if (d != EGL_NO_DISPLAY) displays.push_back(d);
    return displays;
  }

  bool try_display(EGLDisplay display) {
    EGLint major = 0, minor = 0;
    if (!eglInitialize(display, &major, &minor)) return false;
    const EGLint attributes[] = {EGL_RED_SIZE, 8, EGL_GREEN_SIZE, 8, EGL_BLUE_SIZE, 8,
                                 EGL_ALPHA_SIZE, 8, EGL_DEPTH_SIZE, 24, EGL_STENCIL_SIZE, 8,
                                 EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
    EGLConfig config;
    EGLint count = 0;
    if (!eglChooseConfig(display, attributes, &config, 1, &count) || count < 1) {
      // Surfaceless displays may offer no configs at all; a config-less context still works.
      config = nullptr;
    }
    if (!eglBindAPI(EGL_OPENGL_API)) return false;
    EGLContext context = eglCreateContext(display, config, EGL_NO_CONTEXT, nullptr);
    if (context == EGL_NO_CONTEXT) {
      eglTerminate(display);
      return false;
    }
    if (!eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context)) {
      eglDestroyContext(display, context);
      eglTerminate(display);
      return false;
    }
    display_ = display;
    context_ = context;
    return true;
  }

  EGLDisplay display_ = EGL_NO_DISPLAY;
  EGLContext context_ = EGL_NO_CONTEXT;
  std::string error_;
};

// Holds the render lock with the context current on this thread, released again at the end.
class CurrentContext {
 public:
  CurrentContext() : lock_(render_mutex()) { EglContext::instance().make_current(); }
  ~CurrentContext() { EglContext::instance().release(); }

 private:
  std::lock_guard<std::mutex> lock_;
};

}  // namespace

bool rendering_available(std::string* why) {
  std::lock_guard<std::mutex> lock(render_mutex());
  EglContext& egl = EglContext::instance();
  if (!egl.ok() && why) *why = egl.error();
  return egl.ok();
}

Renderer::Renderer(mjModel* model, int width, int height, RenderQuality quality,
                   const std::string& camera)
    : width_(width), height_(height) {
  if (width < 1 || height < 1 || width > 4096 || height > 4096)
    throw Error("image size " + std::to_string(width) + "x" + std::to_string(height) +
                " is out of range (1..4096)");
  camera_id_ = mj_name2id(model, mjOBJ_CAMERA, camera.c_str());
  if (camera_id_ < 0) throw Error("camera '" + camera + "' is not in the scene");
  // The camera's up axis is the second column of its orientation matrix.
  upside_down_camera_ = model->cam_mat0[9 * camera_id_ + 7] < 0;

  model->vis.global.offwidth = std::max(model->vis.global.offwidth, width);
  model->vis.global.offheight = std::max(model->vis.global.offheight, height);
  if (!quality.multisampling) model->vis.quality.offsamples = 0;

  CurrentContext current;
  mjv_defaultScene(&scene_);
  mjv_defaultOption(&option_);
  mjv_defaultCamera(&camera_);
  mjv_defaultPerturb(&perturb_);
  mjr_defaultContext(&context_);
  mjv_makeScene(model, &scene_, 1000);
  mjr_makeContext(model, &context_, mjFONTSCALE_100);
  if (!context_.offFBO) {
    mjv_freeScene(&scene_);
    mjr_freeContext(&context_);
    throw Error("cannot render: MuJoCo could not create an offscreen framebuffer");
  }
  scene_.flags[mjRND_SHADOW] = quality.shadows;
  scene_.flags[mjRND_REFLECTION] = quality.reflections;
  camera_.type = mjCAMERA_FIXED;
  camera_.fixedcamid = camera_id_;
  buffer_.resize(static_cast<size_t>(width) * height * 3);
}

Renderer::~Renderer() {
  CurrentContext current;
  mjr_freeContext(&context_);
  mjv_freeScene(&scene_);
}

Image Renderer::render(const mjModel* model, mjData* data) {
  CurrentContext current;
  mjv_updateScene(model, data, &option_, &perturb_, &camera_, mjCAT_ALL, &scene_);
  mjr_setBuffer(mjFB_OFFSCREEN, &context_);
  const mjrRect viewport = {0, 0, width_, height_};
  mjr_render(viewport, &scene_, &context_);
  mjr_readPixels(buffer_.data(), nullptr, viewport, &context_);

  Image image(width_, height_);
  const size_t row_bytes = static_cast<size_t>(width_) * 3;
  for (int r = 0; r < height_; ++r) {
    const int gl_row = upside_down_camera_ ? r : height_ - 1 - r;
    std::memcpy(image.pixels.data() + r * row_bytes, buffer_.data() + gl_row * row_bytes, row_bytes);
  }
  return image;
}

}  // namespace erlvlm::env

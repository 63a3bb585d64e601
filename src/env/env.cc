#include "erlvlm/env/env.h"

#include <algorithm>
#include <cmath>

#include "erlvlm/core/error.h"
#include "metaworld/sawyer_env.h"

namespace erlvlm::env {
namespace {

using metaworld::SawyerTask;

struct TaskEntry {
  const char* name;
  std::unique_ptr<SawyerTask> (*make)();
  double progress_goal;  // StepInfo::progress of a finished task
};

// drawer-open's progress is the opening in m (success from ~0.13); the others' is minus a
// distance to the target, 0 when done.
const TaskEntry kTasks[] = {
    {"sweep-into", metaworld::make_sweep_into_task, 0.0},
    {"drawer-open", metaworld::make_drawer_open_task, 0.16},
    {"soccer", metaworld::make_soccer_task, 0.0},
};

std::string joined_task_names() {
  std::string s;
  for (const TaskEntry& t : kTasks) s += (s.empty() ? "" : ", ") + std::string(t.name);
  return s;
}

}  // namespace

std::vector<std::string> task_names() {
  std::vector<std::string> names;
  for (const TaskEntry& t : kTasks) names.push_back(t.name);
  return names;
}

std::string canonical_task_name(const std::string& name) {
  const std::string suffix = "-v2";
  std::string base = name;
  if (base.size() > suffix.size() && base.compare(base.size() - suffix.size(), suffix.size(), suffix) == 0)
    base.resize(base.size() - suffix.size());
  for (const TaskEntry& t : kTasks)
    if (base == t.name) return base;
  throw Error("unknown task '" + name + "' (known: " + joined_task_names() + ")");
}

double task_progress_goal(const std::string& task) {
  const std::string name = canonical_task_name(task);
  for (const TaskEntry& t : kTasks)
    if (name == t.name) return t.progress_goal;
  return 0;
}

double episode_progress(double progress, double start, double goal) {
  return goal != start ? std::clamp((progress - start) / (goal - start), 0.0, 1.0) : 0.0;
}

ConfigSchema env_config_schema() {
  ConfigSchema schema;
  schema.add_string("task", "sweep-into", "MetaWorld task: sweep-into, drawer-open or soccer (a -v2 suffix is accepted)")
      .add_string("init", "fixed",
                  "start state: fixed (ERL-VLM's, as in the paper), random (MetaWorld's hand start and object "
                  "ranges, seeded) or random-objects (ERL-VLM's hand start, MetaWorld's object ranges)",
                  {"fixed", "random", "random-objects"})
      .add_string("assets", "builtin", "scene source: builtin (the project's own MJCF) or metaworld:DIR (MetaWorld's asset folder)")
      .add_int("image_size", 224, "rendered image width and height in pixels")
      .add_string("render_quality", "fast", "fast (no shadows, multisampling or reflections) or full (as the scene XML says)",
                  {"fast", "full"})
      .add_int("render_size", 0, "render at this size, then crop and resize to image_size (0: render at image_size)")
      .add_double_list("render_crop", {},
                       "[TOP, LEFT, SIZE]: the square cut out of the render_size frame before the resize "
                       "(RL-VLM-F's 300 px crop of a 480 px frame: [100, 100, 300]); empty: none")
      .add_int("max_episode_steps", 500, "steps per episode (truncation)")
      .add_string("camera", "", "camera name; empty: the task's ERL-VLM camera (<task>-v2)");
  return schema;
}

namespace {
// [TOP, LEFT, SIZE] in whole pixels inside a frame of `frame` pixels a side, or empty.
std::vector<int> crop_from(const std::vector<double>& box, int64_t frame) {
  if (box.empty()) return {};
  std::vector<int> v;
  for (double x : box) {
    if (x != std::floor(x) || x < 0 || x > 4096) break;
    v.push_back(static_cast<int>(x));
  }
  if (v.size() != 3 || box.size() != 3 || v[2] < 1)
    throw Error("render_crop must be [TOP, LEFT, SIZE] in whole pixels, SIZE >= 1");
  if (v[0] + v[2] > frame || v[1] + v[2] > frame)
    throw Error("render_crop [" + std::to_string(v[0]) + ", " + std::to_string(v[1]) + ", " + std::to_string(v[2]) +
                "] lies outside the " + std::to_string(frame) + " px frame (render_size)");
  return v;
}
}  // namespace

std::unique_ptr<Env> make_env(const Config& config) {
  const std::string task = canonical_task_name(config.get_string("task"));
  metaworld::SawyerOptions options;
  const std::string init = config.get_string("init");
  options.start = init == "random"           ? metaworld::StartMode::Random
                  : init == "random-objects" ? metaworld::StartMode::RandomObjects
                                             : metaworld::StartMode::Fixed;
  options.assets = config.get_string("assets");
  const int64_t size = config.get_int("image_size");
  if (size < 1 || size > 4096) throw Error("image_size must be in 1..4096, got " + std::to_string(size));
  options.image_size = static_cast<int>(size);
  options.render_quality = config.get_string("render_quality") == "full" ? RenderQuality::full() : RenderQuality::fast();
  const int64_t render = config.get_int("render_size");
  if (render < 0 || render > 4096) throw Error("render_size must be in 0..4096, got " + std::to_string(render));
  options.render_size = static_cast<int>(render);
  options.crop = crop_from(config.get_double_list("render_crop"), render > 0 ? render : size);
  const int64_t steps = config.get_int("max_episode_steps");
  if (steps < 1 || steps > 1000000) throw Error("max_episode_steps must be in 1..1000000, got " + std::to_string(steps));
  options.max_episode_steps = static_cast<int>(steps);
  options.camera = config.get_string("camera");
  for (const TaskEntry& t : kTasks)
    if (task == t.name) return std::make_unique<metaworld::SawyerEnv>(t.make(), options);
  throw Error("unknown task '" + task + "'");
}

}  // namespace erlvlm::env

// Loading a task's MJCF, from the built-in text or from MetaWorld's asset folder.
#include <cstring>

#include <filesystem>
#include <memory>
#include <mutex>

#include "erlvlm/core/error.h"
#include "sawyer_env.h"

namespace erlvlm::env::metaworld {
namespace {

constexpr const char* kMetaworldPrefix = "metaworld:";

mjModel* load_builtin(const SawyerTask& task) {
  const std::string xml = task.builtin_xml();
  const std::string file = "erlvlm_" + task.name() + ".xml";
  auto vfs = std::make_unique<mjVFS>();  // ~2 MB of name slots: keep it off the stack
  mj_defaultVFS(vfs.get());
  if (mj_makeEmptyFileVFS(vfs.get(), file.c_str(), static_cast<int>(xml.size())) != 0)
    throw Error("cannot stage the built-in scene for " + task.name());
  std::memcpy(vfs->filedata[mj_findFileVFS(vfs.get(), file.c_str())], xml.data(), xml.size());
  char error[1000] = "";
  mjModel* model = mj_loadXML(file.c_str(), vfs.get(), error, sizeof error);
  mj_deleteVFS(vfs.get());
  if (!model) throw Error("built-in scene for " + task.name() + " does not compile: " + error);
  return model;
}

// MuJoCo 2.2.2 resolves texture files of included XML files against the working directory,
// so the load runs inside assets/sawyer_xyz/. The working directory is process-wide: loads
// are serialised and it is restored at once.
mjModel* load_metaworld(const SawyerTask& task, const std::string& dir) {
  namespace fs = std::filesystem;
  const fs::path xml_dir = fs::path(dir) / "sawyer_xyz";
  const fs::path xml = xml_dir / task.metaworld_xml();
  if (!fs::is_regular_file(xml))
    throw Error("MetaWorld asset folder '" + dir + "' has no " + (fs::path("sawyer_xyz") / task.metaworld_xml()).string());
  static std::mutex cwd_mutex;
  std::lock_guard<std::mutex> lock(cwd_mutex);
  const fs::path previous = fs::current_path();
  char error[1000] = "";
  fs::current_path(xml_dir);
  mjModel* model = mj_loadXML(task.metaworld_xml().c_str(), nullptr, error, sizeof error);
  fs::current_path(previous);
  if (!model) throw Error("cannot load " + xml.string() + ": " + error);
  return model;
}

}  // namespace

mjModel* load_sawyer_model(const SawyerTask& task, const std::string& assets) {
  if (assets == "builtin") return load_builtin(task);
  if (assets.rfind(kMetaworldPrefix, 0) == 0) return load_metaworld(task, assets.substr(std::strlen(kMetaworldPrefix)));
  throw Error("assets must be 'builtin' or 'metaworld:DIR', got '" + assets + "'");
}

}  // namespace erlvlm::env::metaworld

#include "erlvlm/offline/relabel.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <limits>

#include "erlvlm/compute/threads.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/image.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/data/demonstrations.h"
#include "erlvlm/offline/offline_train.h"
#include "erlvlm/reward/ensemble.h"

namespace erlvlm::offline {
namespace fs = std::filesystem;

namespace {

// Frames [first, first + count) of `images` as uint8 [count, 3, S, S], resized (area average)
// when the dataset's frames are not the model's size.
void frames_chw(const data::ImageArray& images, int64_t first, int64_t count, int64_t size, torch::Tensor& out) {
  if (!out.defined() || out.size(0) != count) out = torch::empty({count, 3, size, size}, torch::kUInt8);
  uint8_t* dst = out.data_ptr<uint8_t>();
  const int64_t plane = size * size, frame_bytes = static_cast<int64_t>(images.height) * images.width * 3;
  const bool same_size = images.width == size && images.height == size;
  Image img, sized;
  if (!same_size) img = Image(images.width, images.height);
  for (int64_t i = 0; i < count; ++i) {
    const uint8_t* src = images.pixels.data() + (first + i) * frame_bytes;
    if (!same_size) {
      std::copy_n(src, frame_bytes, img.pixels.begin());
      sized = resize_image(img, static_cast<int>(size), static_cast<int>(size));
      src = sized.pixels.data();
    }
    for (int64_t p = 0; p < plane; ++p)
      for (int c = 0; c < 3; ++c) dst[(i * 3 + c) * plane + p] = src[p * 3 + c];
  }
}

}  // namespace

RelabelSummary relabel_dataset(const std::string& data_path, const std::string& model_dir, const std::string& out_path,
                               const RelabelSettings& s) {
  if (out_path.empty()) throw Error("offline relabel needs --out FILE.hdf5");
  std::error_code ec;
  if (fs::exists(out_path) && (fs::equivalent(data_path, out_path, ec) || fs::path(data_path) == fs::path(out_path)))
    throw Error(out_path + ": is the input file; relabel writes a new file and never touches its input");
  if (fs::exists(out_path) && !s.replace) throw Error(out_path + ": exists (give another --out, or --force to replace it)");
  const fs::path out_parent = fs::absolute(out_path).parent_path();
  if (!fs::is_directory(out_parent)) throw Error(out_path + ": folder " + out_parent.string() + " does not exist");
  compute::set_compute_threads(s.threads, -1);
  reward::RewardEnsemble ensemble = reward::RewardEnsemble::load(model_dir);
  if (ensemble.spec().kind != reward::NetKind::Cnn)
    throw Error(model_dir + ": relabel takes an image reward model; this one is a state-action MLP");
  data::Dataset dataset = data::read_hdf5(data_path);
  for (const auto& d : dataset.demos)
    if (!d.image_obs.count(s.image_key))
      throw Error(data_path + ": /data/" + d.name + "/obs/" + s.image_key + ": no such image key (--image-key)");

  const auto t0 = std::chrono::steady_clock::now();
  const int64_t size = ensemble.spec().image_size, batch = std::max<int64_t>(1, s.batch);
  const std::vector<float> sparse = step_rewards(dataset, RewardSource::Sparse, data_path);
  RelabelSummary summary;
  summary.demos = static_cast<int64_t>(dataset.demos.size());
  summary.min_reward = std::numeric_limits<double>::infinity();
  summary.max_reward = -summary.min_reward;
  double sum = 0;
  size_t row = 0;
  Progress progress("relabel", dataset.total_steps(), s.show_progress);
  torch::Tensor chunk;
  torch::NoGradGuard no_grad;
  for (auto& d : dataset.demos) {
    const data::ImageArray& images = d.image_obs.at(s.image_key);
    const int64_t T = d.steps();
    std::vector<float> frame_rewards;
    frame_rewards.reserve(static_cast<size_t>(T));
    for (int64_t first = 0; first < T; first += batch) {
      const int64_t count = std::min(batch, T - first);
      frames_chw(images, first, count, size, chunk);
      // The camera is fixed: the CNN computes only what differs from the dataset's first frame.
      if (!ensemble.has_reference_frame()) ensemble.set_reference_frame(chunk[0].clone());
      const torch::Tensor r = ensemble.mean_rewards(chunk).contiguous();
      const float* v = r.data_ptr<float>();
      for (int64_t i = 0; i < count; ++i) {
        frame_rewards.push_back(v[i]);
        sum += v[i];
        summary.min_reward = std::min<double>(summary.min_reward, v[i]);
        summary.max_reward = std::max<double>(summary.max_reward, v[i]);
      }
      summary.frames += count;
      progress.update(summary.frames);
    }
    // Step t's reward is that of the state its action reached: frame t + 1 (the last step's
    // successor is not recorded; its own frame stands in).
    data::FloatArray learned, sparse_rows;
    for (int64_t t = 0; t < T; ++t) learned.values.push_back(frame_rewards[static_cast<size_t>(std::min(t + 1, T - 1))]);
    sparse_rows.values.assign(sparse.begin() + static_cast<ptrdiff_t>(row), sparse.begin() + static_cast<ptrdiff_t>(row + T));
    row += static_cast<size_t>(T);
    d.per_step[kLearnedRewardKey] = std::move(learned);
    d.per_step[kSparseRewardKey] = std::move(sparse_rows);
  }
  progress.finish();
  summary.mean_reward = summary.frames ? sum / static_cast<double>(summary.frames) : 0;
  dataset.attributes["relabelled_with"] = fs::absolute(model_dir).string();
  data::write_hdf5(dataset, out_path);
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

}  // namespace erlvlm::offline

#pragma once
// What the loop keeps of each stored step besides its transition (rl::ReplayBuffer), indexed
// like the buffer's slots: the episode bookkeeping and ground truth (for the query pool, the
// synthetic teacher and the plots), the simulator state, and the frame the reward model sees.
#include <torch/torch.h>

#include <memory>
#include <vector>

#include "erlvlm/core/image.h"
#include "erlvlm/env/env.h"
#include "erlvlm/train/frame_store.h"

namespace erlvlm::train {

// How a step's frame is kept: not at all (env-reward), raw, zstd-compressed (CompressedFrames),
// or only as its simulator state, re-rendered when needed.
enum class FrameKeeping { None, Raw, Compressed, Rerendered };

struct StepInfo {
  int64_t episode = -1;
  int64_t episode_step = 0;  // 0: the first step of its episode
  double progress = 0;       // in [0, 1] (episode_progress)
  bool success = false;
  double true_reward = 0;
};

class StepStore {
 public:
  // `render_env` re-renders frames from simulator states; required unless frames are None.
  StepStore(int64_t capacity, int64_t state_dim, int64_t image_size, FrameKeeping keeping,
            std::unique_ptr<env::Env> render_env);

  int64_t capacity() const { return capacity_; }
  int64_t frame_bytes() const { return 3 * image_size_ * image_size_; }
  FrameKeeping keeping() const { return keeping_; }

  // Records a step. With frames kept in any form, `sim_state` and `frame` (CHW uint8) are given.
  void put(int64_t slot, const StepInfo& info, const std::vector<double>* sim_state, const uint8_t* frame);
  StepInfo info(int64_t slot) const;

  void frame(int64_t slot, uint8_t* chw);
  Image image(int64_t slot);
  // The slot's simulator state rendered anew by `env` (another render quality than the run's).
  Image rendered_image(int64_t slot, env::Env& env) const;
  // The frames of `slots` [n, 3, S, S]: stored ones decoded on every core, re-rendered ones on
  // this thread (one EGL context).
  torch::Tensor frames(const torch::Tensor& slots);
  torch::Tensor true_rewards(const torch::Tensor& slots) const;  // float32 [n]
  // The first frame this process put: the camera is fixed, so most of every later frame
  // repeats it (RewardEnsemble::set_reference_frame). Empty before the first put.
  const std::vector<uint8_t>& first_frame() const { return first_frame_; }

  void save(torch::serialize::OutputArchive& archive);
  // Compressed frames are not checkpointed (4 GB at the paper's scale): the first `stored`
  // slots are re-rendered from their simulator states (set_state + render is bit-for-bit).
  void load(torch::serialize::InputArchive& archive, int64_t stored);

 private:
  void render(int64_t slot, uint8_t* chw);
  void keep_frame(int64_t slot, const uint8_t* chw);
  template <typename F>
  void each_tensor(F&& f);

  int64_t capacity_, state_dim_, image_size_;
  FrameKeeping keeping_;
  std::unique_ptr<env::Env> render_env_;
  std::unique_ptr<CompressedFrames> packed_;
  torch::Tensor frames_;       // [cap, 3, S, S] uint8 (Raw)
  torch::Tensor states_;       // [cap, state_dim] float64 (frames kept in any form)
  torch::Tensor episode_;      // [cap] int64
  torch::Tensor ep_step_;      // [cap] int64
  torch::Tensor progress_;     // [cap] float64
  torch::Tensor success_;      // [cap] uint8
  torch::Tensor true_reward_;  // [cap] float64
  std::vector<uint8_t> first_frame_;
};

// A CHW uint8 frame from an env render (of image_size pixels), and back.
void image_to_chw(const Image& img, int64_t size, uint8_t* out);
Image chw_to_image(const uint8_t* chw, int64_t size);

}  // namespace erlvlm::train

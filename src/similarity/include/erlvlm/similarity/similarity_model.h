#pragma once
// The similarity-score rewards of the paper's baselines, from a user's TorchScript model folder
// (model_info.h): CLIP score, RL-VLM-F's 2 cos(frame, description) - 1 per frame, and RoboCLIP,
// the dot product of an episode's video embedding with the description's (or a demonstration
// video's) embedding.
#include <torch/torch.h>

#include <memory>
#include <string>

#include "erlvlm/similarity/model_info.h"

namespace erlvlm::similarity {

class SimilarityModel {
 public:
  // Loads DIR and checks it against model.yaml (a probe batch through the encoder); anything
  // wrong is one erlvlm::Error naming the file.
  SimilarityModel(const std::string& dir, ModelKind kind);
  ~SimilarityModel();
  SimilarityModel(const SimilarityModel&) = delete;
  SimilarityModel& operator=(const SimilarityModel&) = delete;

  const ModelInfo& info() const { return info_; }
  ModelKind kind() const { return kind_; }
  // The embedding scores compare with: text_embedding.pt's, or a demonstration's (use_demo_video).
  const torch::Tensor& target() const { return target_; }

  // Image models: N x 3 x H x W uint8 frames -> N x embed_dim, through the encoder in batches.
  torch::Tensor embed_frames(const torch::Tensor& frames, int64_t batch) const;
  // RL-VLM-F's CLIP score of each frame: 2 cos - 1 (N floats).
  torch::Tensor frame_scores(const torch::Tensor& frames, int64_t batch) const;

  // Video models: an episode's T x 3 x H x W uint8 frames, subsampled to clip_frames -> embed_dim.
  torch::Tensor embed_episode(const torch::Tensor& frames) const;
  // RoboCLIP's reward of an episode: target . embedding (unnormalised, as RoboCLIP computes it).
  float episode_score(const torch::Tensor& frames) const;
  // The target becomes a demonstration's embedding: FILE holds its frames, a uint8 tensor
  // T x H x W x 3 saved with torch.save (scripts/export_roboclip.py --demo writes one).
  void use_demo_video(const std::string& file);

 private:
  torch::Tensor encode(const torch::Tensor& input) const;
  torch::Tensor preprocess(const torch::Tensor& frames) const;  // uint8 N x 3 x H x W -> float N x 3 x S x S

  struct Encoder;
  ModelInfo info_;
  ModelKind kind_;
  std::string dir_;
  std::unique_ptr<Encoder> encoder_;
  torch::Tensor target_;
};

// A tensor saved with torch.save (Python) or torch::pickle_save; `what` names it in errors.
torch::Tensor load_saved_tensor(const std::string& file);

}  // namespace erlvlm::similarity

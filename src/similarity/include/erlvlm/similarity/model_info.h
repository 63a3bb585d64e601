#pragma once
// A similarity model's folder, as any exporter may write it (docs/SIMILARITY.md):
//   model.yaml        name, input_size, mean, std, embed_dim (and clip_frames for a video model)
//   image_encoder.pt  TorchScript: float N x 3 x S x S (video: N x 3 x T x S x S), normalised,
//                     -> N x embed_dim
//   text_embedding.pt the task description's embedding (embed_dim values, torch.save)
// This header reads model.yaml only (no torch); similarity_model.h loads the rest.
#include <array>
#include <cstdint>
#include <string>

namespace erlvlm::similarity {

// Image: CLIP score (one frame at a time). Video: RoboCLIP (a clip of clip_frames frames).
enum class ModelKind { Image, Video };

struct ModelInfo {
  std::string name;
  int64_t input_size = 0;  // S: frames are resized and centre-cropped to S x S
  std::array<float, 3> mean{}, std{};  // per RGB channel, of pixel values in [0, 1]
  int64_t embed_dim = 0;
  int64_t clip_frames = 0;  // video models only
  // The description text_embedding.pt embeds, where the exporter recorded it (else empty).
  std::string text;
};

// DIR/model.yaml, checked: a missing file, malformed YAML, a missing key or a bad value is one
// erlvlm::Error naming the file and the key. `kind` says which keys belong (clip_frames only
// for a video model), so that one method's folder given to the other is refused.
ModelInfo read_model_info(const std::string& dir, ModelKind kind);

}  // namespace erlvlm::similarity

// The module's only libtorch file (TorchScript loading, the encoder's batches, the scores).
#include "erlvlm/similarity/similarity_model.h"

#include <torch/script.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "erlvlm/core/error.h"
#include "erlvlm/similarity/preprocess.h"

namespace erlvlm::similarity {
namespace fs = std::filesystem;

namespace {

// A libtorch error in one line, without its C++ backtrace: for an error inside TorchScript, the
// last line of its traceback ("RuntimeError: mat1 and mat2 shapes cannot be multiplied ...").
std::string first_line(const std::exception& e) {
  const auto* c10 = dynamic_cast<const c10::Error*>(&e);
  std::string s = c10 ? c10->what_without_backtrace() : e.what();
  const size_t error = s.rfind("Error: ");
  if (s.rfind("The following operation failed in the TorchScript interpreter", 0) == 0 && error != std::string::npos) {
    const size_t start = s.rfind('\n', error);
    s = s.substr(start == std::string::npos ? 0 : start + 1);
  }
  const size_t nl = s.find('\n');
  return nl == std::string::npos ? s : s.substr(0, nl);
}

std::string shape_text(const torch::Tensor& t) {
  std::string s;
  for (int64_t d : t.sizes()) s += (s.empty() ? "" : "x") + std::to_string(d);
  return s;
}

void need_file(const fs::path& file) {
  if (!fs::is_regular_file(file)) throw Error(file.string() + ": no such file");
}

}  // namespace

torch::Tensor load_saved_tensor(const std::string& file) {
  need_file(file);
  std::ifstream in(file, std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  torch::IValue v;
  try {
    v = torch::pickle_load(bytes);
  } catch (const std::exception& e) {
    throw Error(file + ": not a tensor saved with torch.save (" + first_line(e) + ")");
  }
  if (!v.isTensor()) throw Error(file + ": holds a " + v.tagKind() + ", not a tensor (torch.save(tensor, path))");
  return v.toTensor();
}

struct SimilarityModel::Encoder {
  torch::jit::Module module;
};

SimilarityModel::SimilarityModel(const std::string& dir, ModelKind kind)
    : info_(read_model_info(dir, kind)), kind_(kind), dir_(dir), encoder_(std::make_unique<Encoder>()) {
  const fs::path encoder_file = fs::path(dir) / "image_encoder.pt";
  need_file(encoder_file);
  try {
    encoder_->module = torch::jit::load(encoder_file.string());
  } catch (const std::exception& e) {
    throw Error(encoder_file.string() + ": not a TorchScript file (" + first_line(e) + ")");
  }
  encoder_->module.eval();
  // A probe batch: a model.yaml whose input size or embedding size the encoder does not have is
  // refused here, not thousands of steps into a run.
  const int64_t S = info_.input_size, D = info_.embed_dim;
  const auto probe = kind == ModelKind::Image ? torch::zeros({1, 3, S, S}) : torch::zeros({1, 3, info_.clip_frames, S, S});
  torch::Tensor out;
  try {
    out = encode(probe);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(encoder_file.string() + ": does not take a " + shape_text(probe) + " batch (model.yaml input_size " +
                std::to_string(S) + (kind == ModelKind::Video ? ", clip_frames " + std::to_string(info_.clip_frames) : "") +
                "): " + first_line(e));
  }
  if (out.dim() != 2 || out.size(0) != 1 || out.size(1) != D)
    throw Error(encoder_file.string() + ": returns " + shape_text(out) + " for a " + shape_text(probe) +
                " batch; model.yaml embed_dim is " + std::to_string(D));
  const fs::path text_file = fs::path(dir) / "text_embedding.pt";
  target_ = load_saved_tensor(text_file.string()).to(torch::kFloat32).flatten().contiguous();
  if (target_.numel() != D)
    throw Error(text_file.string() + ": " + std::to_string(target_.numel()) + " values, model.yaml embed_dim is " +
                std::to_string(D));
}

SimilarityModel::~SimilarityModel() = default;

torch::Tensor SimilarityModel::encode(const torch::Tensor& input) const {
  torch::NoGradGuard no_grad;
  const torch::IValue out = encoder_->module.forward({input});
  if (!out.isTensor())
    throw Error((fs::path(dir_) / "image_encoder.pt").string() + ": returns a " + out.tagKind() + ", not a tensor");
  return out.toTensor().to(torch::kFloat32);
}

torch::Tensor SimilarityModel::preprocess(const torch::Tensor& frames) const {
  if (frames.dim() != 4 || frames.size(1) != 3 || frames.scalar_type() != torch::kUInt8)
    throw Error("internal: frames must be uint8 N x 3 x H x W, got " + shape_text(frames));
  const auto in = frames.contiguous();
  const int64_t S = info_.input_size;
  auto out = torch::empty({in.size(0), 3, S, S});
  preprocess_frames(in.data_ptr<uint8_t>(), in.size(0), in.size(2), in.size(3), info_, out.data_ptr<float>());
  return out;
}

torch::Tensor SimilarityModel::embed_frames(const torch::Tensor& frames, int64_t batch) const {
  if (kind_ != ModelKind::Image) throw Error("internal: frame embeddings of a video model");
  std::vector<torch::Tensor> parts;
  for (int64_t i = 0; i < frames.size(0); i += batch) parts.push_back(encode(preprocess(frames.slice(0, i, i + batch))));
  return parts.empty() ? torch::zeros({0, info_.embed_dim}) : torch::cat(parts);
}

torch::Tensor SimilarityModel::frame_scores(const torch::Tensor& frames, int64_t batch) const {
  // RL-VLM-F's clip_infer_score: both embeddings normalised, their dot product; its training
  // loop then takes 2 * score - 1 ("scale it [-1, 1]").
  const auto e = embed_frames(frames, batch);
  const auto cos = torch::mv(e / e.norm(2, 1, true), target_ / target_.norm());
  return cos * 2 - 1;
}

torch::Tensor SimilarityModel::embed_episode(const torch::Tensor& frames) const {
  if (kind_ != ModelKind::Video) throw Error("internal: a video embedding of an image model");
  const auto idx = subsample_indices(frames.size(0), info_.clip_frames);
  const auto clip = preprocess(frames.index_select(0, torch::tensor(idx)));  // T x 3 x S x S
  return encode(clip.permute({1, 0, 2, 3}).unsqueeze(0).contiguous())[0];   // 1 x 3 x T x S x S in
}

float SimilarityModel::episode_score(const torch::Tensor& frames) const {
  return torch::dot(target_, embed_episode(frames)).item<float>();
}

void SimilarityModel::use_demo_video(const std::string& file) {
  const auto video = load_saved_tensor(file);
  if (video.dim() != 4 || video.size(3) != 3 || video.size(0) < 1 || video.scalar_type() != torch::kUInt8)
    throw Error(file + ": a demonstration's frames are uint8 T x H x W x 3, got " + shape_text(video) + " " +
                std::string(c10::toString(video.scalar_type())));
  target_ = embed_episode(video.permute({0, 3, 1, 2}).contiguous());
}

}  // namespace erlvlm::similarity

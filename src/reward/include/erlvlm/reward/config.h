#pragma once
// The reward learner's settings. Keys use the reference code's names where it has one
// (reward_loss, batch_stratify, weighting_loss, ensemble_size, softmax_temp, reward_lr, ...),
// so `erlvlm reward fit` and `erlvlm train` read the same keys with the same meaning.
#include <cstdint>
#include <string>

#include "erlvlm/core/config.h"

namespace erlvlm::reward {

enum class LossKind { Mae, CrossEntropy, CrossEntropyLabelSmoothing };
enum class NetKind { Cnn, Mlp };

LossKind parse_loss_kind(const std::string& name);  // "mae" | "ce" | "ce-ls"
std::string loss_kind_name(LossKind kind);

struct FitSettings {
  LossKind loss = LossKind::Mae;       // reward_loss: ERL-VLM uses MAE (eq. 3); RbRL uses CE (eq. 2)
  bool stratify = true;                // batch_stratify: every batch holds every class
  bool class_weights = true;           // weighting_loss
  double softmax_temp = 30.0;          // k in the rating model
  double label_smoothing = 0.1;        // r for ce-ls: target (1 - r) onehot + r / n
  double lr = 3e-4;                    // reward_lr (Adam)
  int64_t batch_size = 512;            // reward_train_batch
  int64_t max_passes = 10;             // epochs (the reference's reward_update)
  int64_t least_passes = 0;            // least_reward_update: no early stop before pass index > this
  double acc_stop = 0.97;              // reward_acc_stop: stop once training accuracy exceeds it
  bool bf16 = false;                   // reward_fit_precision=bf16: CNN forward/backward in bfloat16
  uint64_t seed = 1;
};

struct NetSpec {
  NetKind kind = NetKind::Cnn;
  int64_t image_size = 224;  // CNN: square RGB input, resized on load
  int64_t input_dim = 0;     // MLP: state-action vector length
  int64_t hidden = 256;      // MLP: width
  int64_t layers = 3;        // MLP: hidden layers
  int64_t ensemble_size = 3;
};

// Bounds on sizes a config may ask for: past them memory runs out long before a result (a
// 100,000 px image is 30 GB a frame), so they are refused when the config is read.
constexpr int64_t kMaxImageSize = 1024;
constexpr int64_t kMaxEnsembleSize = 64;
constexpr int64_t kMaxThreads = 1024;

// Declares every reward key with its default (the paper's ERL-VLM settings).
ConfigSchema reward_config_schema();
FitSettings fit_settings_from(const Config& config);
NetSpec net_spec_from(const Config& config);
// `threads`, checked, with 0 resolved to this machine's cores (every command means the same by it).
int compute_threads_from(const Config& config);

}  // namespace erlvlm::reward

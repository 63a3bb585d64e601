#include "erlvlm/reward/config.h"

#include <algorithm>
#include <thread>

#include "erlvlm/compute/threads.h"
#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"

namespace erlvlm::reward {

LossKind parse_loss_kind(const std::string& name) {
  if (name == "mae") return LossKind::Mae;
  if (name == "ce") return LossKind::CrossEntropy;
  if (name == "ce-ls") return LossKind::CrossEntropyLabelSmoothing;
  throw Error("reward_loss must be mae, ce or ce-ls, got '" + name + "'");
}

std::string loss_kind_name(LossKind kind) {
  switch (kind) {
    case LossKind::Mae: return "mae";
    case LossKind::CrossEntropy: return "ce";
    case LossKind::CrossEntropyLabelSmoothing: return "ce-ls";
  }
  return "?";
}

ConfigSchema reward_config_schema() {
  ConfigSchema s;
  s.add_string("reward_net", "cnn", "reward network: image CNN or state-action MLP", {"cnn", "mlp"})
      .add_int("image_size", 224,
               "frames are image_size x image_size. The reward CNN reads every pixel only at 47 + 24k "
               "(47, 71, 95, ..., 215, 239); it resizes other sizes by area to the one below "
               "(224 -> 215, the net 224 builds; 64 -> 47), so every pixel counts")
      .add_int("ensemble_size", 3, "members of the reward ensemble (reward = their mean)")
      .add_int("reward_hidden", 256, "MLP reward net: hidden width")
      .add_int("reward_layers", 3, "MLP reward net: hidden layers")
      .add_string("reward_loss", "mae", "rating loss: MAE (ERL-VLM), CE (RbRL), CE with label smoothing",
                  {"mae", "ce", "ce-ls"})
      .add_bool("batch_stratify", true, "stratified batches: every batch holds every rating class")
      .add_bool("weighting_loss", true, "weight samples by inverse class frequency")
      .add_double("softmax_temp", 30.0, "temperature k of the rating model")
      .add_double("label_smoothing", 0.1, "r for reward_loss=ce-ls: target (1-r) onehot + r/n")
      .add_double("reward_lr", 3e-4, "Adam learning rate of the reward ensemble")
      .add_int("reward_train_batch", 512, "segments per reward-learning batch")
      .add_int("epochs", 10, "at most this many passes over the rating dataset per fit")
      .add_int("least_reward_update", 0, "no early stop before this pass index")
      .add_double("reward_acc_stop", 0.97, "stop a fit once training accuracy exceeds this")
      .add_string("reward_fit_precision", "fp32",
                  "the image CNN's convolutions in fits: fp32, or bf16 (autocast: bf16 arithmetic, "
                  "fp32 weights, loss and optimiser; needs AVX512-BF16)",
                  {"fp32", "bf16"})
      .add_int("seed", 1, "seed of initialisation and batch order")
      .add_int("threads", 2, "compute threads (0 = all cores)");
  return s;
}

FitSettings fit_settings_from(const Config& c) {
  FitSettings f;
  f.loss = parse_loss_kind(c.get_string("reward_loss"));
  f.stratify = c.get_bool("batch_stratify");
  f.class_weights = c.get_bool("weighting_loss");
  f.softmax_temp = c.get_double("softmax_temp");
  f.label_smoothing = c.get_double("label_smoothing");
  f.lr = c.get_double("reward_lr");
  f.batch_size = c.get_int("reward_train_batch");
  f.max_passes = c.get_int("epochs");
  f.least_passes = c.get_int("least_reward_update");
  f.acc_stop = c.get_double("reward_acc_stop");
  f.seed = static_cast<uint64_t>(c.get_int("seed"));
  f.bf16 = c.get_string("reward_fit_precision") == "bf16";
  if (f.bf16 && !cpu_has_native_bf16())
    throw Error("reward_fit_precision=bf16 needs a CPU with AVX512-BF16 (this one would emulate it, slower than fp32)");
  if (f.softmax_temp <= 0) throw Error("softmax_temp must be > 0");
  if (f.label_smoothing < 0 || f.label_smoothing >= 1) throw Error("label_smoothing must be in [0, 1)");
  if (f.lr <= 0) throw Error("reward_lr must be > 0");
  if (f.batch_size < 2) throw Error("reward_train_batch must be >= 2");
  if (f.max_passes < 1) throw Error("epochs must be >= 1");
  if (c.get_int("seed") < 0) throw Error("seed must be >= 0, got " + std::to_string(c.get_int("seed")));
  return f;
}

int compute_threads_from(const Config& c) {
  return compute::resolve_compute_threads(c.get_int("threads"), kMaxThreads, "threads");
}

NetSpec net_spec_from(const Config& c) {
  NetSpec s;
  s.kind = c.get_string("reward_net") == "mlp" ? NetKind::Mlp : NetKind::Cnn;
  s.image_size = c.get_int("image_size");
  s.hidden = c.get_int("reward_hidden");
  s.layers = c.get_int("reward_layers");
  s.ensemble_size = c.get_int("ensemble_size");
  if (s.ensemble_size < 1 || s.ensemble_size > kMaxEnsembleSize)
    throw Error("ensemble_size must be in 1.." + std::to_string(kMaxEnsembleSize) + ", got " + std::to_string(s.ensemble_size));
  if (s.kind == NetKind::Cnn && (s.image_size < 47 || s.image_size > kMaxImageSize))
    throw Error("image_size must be in 47.." + std::to_string(kMaxImageSize) + " for the reward CNN, got " +
                std::to_string(s.image_size));
  return s;
}

}  // namespace erlvlm::reward

#include "step_store.h"

#include <cstring>

#include "erlvlm/core/error.h"

namespace erlvlm::train {

void image_to_chw(const Image& img, int64_t size, uint8_t* out) {
  if (img.width != size || img.height != size)
    throw Error("internal: render size " + std::to_string(img.width) + " differs from image_size");
  const int64_t plane = size * size;
  for (int64_t p = 0; p < plane; ++p)
    for (int c = 0; c < 3; ++c) out[c * plane + p] = img.pixels[p * 3 + c];
}

Image chw_to_image(const uint8_t* chw, int64_t size) {
  Image img(static_cast<int>(size), static_cast<int>(size));
  const int64_t plane = size * size;
  for (int64_t p = 0; p < plane; ++p)
    for (int c = 0; c < 3; ++c) img.pixels[p * 3 + c] = chw[c * plane + p];
  return img;
}

StepStore::StepStore(int64_t capacity, int64_t state_dim, int64_t image_size, FrameKeeping keeping,
                     std::unique_ptr<env::Env> render_env)
    : capacity_(capacity), state_dim_(state_dim), image_size_(image_size), keeping_(keeping),
      render_env_(std::move(render_env)) {
  if (keeping_ != FrameKeeping::None && !render_env_) throw Error("internal: a step store with frames needs an env");
  if (keeping_ == FrameKeeping::Compressed) packed_ = std::make_unique<CompressedFrames>(capacity_, frame_bytes());
  if (keeping_ == FrameKeeping::Raw) frames_ = torch::zeros({capacity_, 3, image_size_, image_size_}, torch::kUInt8);
  states_ = torch::zeros({capacity_, state_dim_}, torch::kFloat64);
  episode_ = torch::full({capacity_}, -1, torch::kInt64);
  ep_step_ = torch::zeros({capacity_}, torch::kInt64);
  progress_ = torch::zeros({capacity_}, torch::kFloat64);
  success_ = torch::zeros({capacity_}, torch::kUInt8);
  true_reward_ = torch::zeros({capacity_}, torch::kFloat64);
}

void StepStore::put(int64_t slot, const StepInfo& info, const std::vector<double>* sim_state, const uint8_t* frame) {
  if (keeping_ != FrameKeeping::None) {
    if (!sim_state || !frame) throw Error("internal: a step without its frame or simulator state");
    std::copy(sim_state->begin(), sim_state->end(), states_.data_ptr<double>() + slot * state_dim_);
    keep_frame(slot, frame);
  }
  episode_.data_ptr<int64_t>()[slot] = info.episode;
  ep_step_.data_ptr<int64_t>()[slot] = info.episode_step;
  progress_.data_ptr<double>()[slot] = info.progress;
  success_.data_ptr<uint8_t>()[slot] = info.success;
  true_reward_.data_ptr<double>()[slot] = info.true_reward;
}

StepInfo StepStore::info(int64_t slot) const {
  StepInfo s;
  s.episode = episode_.data_ptr<int64_t>()[slot];
  s.episode_step = ep_step_.data_ptr<int64_t>()[slot];
  s.progress = progress_.data_ptr<double>()[slot];
  s.success = success_.data_ptr<uint8_t>()[slot] != 0;
  s.true_reward = true_reward_.data_ptr<double>()[slot];
  return s;
}

void StepStore::keep_frame(int64_t slot, const uint8_t* chw) {
  const int64_t n = frame_bytes();
  if (frames_.defined()) std::memcpy(frames_.data_ptr<uint8_t>() + slot * n, chw, n);
  if (packed_) packed_->put(slot, chw);
  if (first_frame_.empty()) first_frame_.assign(chw, chw + n);
}

void StepStore::render(int64_t slot, uint8_t* chw) { image_to_chw(rendered_image(slot, *render_env_), image_size_, chw); }

Image StepStore::rendered_image(int64_t slot, env::Env& env) const {
  const double* s = states_.data_ptr<double>() + slot * state_dim_;
  env.set_state(std::vector<double>(s, s + state_dim_));
  return env.render();
}

void StepStore::frame(int64_t slot, uint8_t* chw) {
  switch (keeping_) {
    case FrameKeeping::Compressed: packed_->get(slot, chw); return;
    case FrameKeeping::Raw: std::memcpy(chw, frames_.data_ptr<uint8_t>() + slot * frame_bytes(), frame_bytes()); return;
    case FrameKeeping::Rerendered: render(slot, chw); return;
    case FrameKeeping::None: throw Error("internal: a frame of a run that keeps none");
  }
}

Image StepStore::image(int64_t slot) {
  std::vector<uint8_t> chw(frame_bytes());
  frame(slot, chw.data());
  return chw_to_image(chw.data(), image_size_);
}

torch::Tensor StepStore::frames(const torch::Tensor& slots) {
  if (frames_.defined()) return frames_.index_select(0, slots);
  auto out = torch::empty({slots.size(0), 3, image_size_, image_size_}, torch::kUInt8);
  const int64_t* slot = slots.data_ptr<int64_t>();
  uint8_t* dest = out.data_ptr<uint8_t>();
  if (packed_) {
    packed_->get_many(slot, slots.size(0), dest);
  } else {
    for (int64_t i = 0; i < slots.size(0); ++i) frame(slot[i], dest + i * frame_bytes());
  }
  return out;
}

torch::Tensor StepStore::true_rewards(const torch::Tensor& slots) const {
  return true_reward_.index_select(0, slots).to(torch::kFloat32);
}

// The tensors by archive name, listed once for save and load.
template <typename F>
void StepStore::each_tensor(F&& f) {
  if (frames_.defined()) f("frames", frames_);
  f("states", states_);
  f("episode", episode_);
  f("ep_step", ep_step_);
  f("progress", progress_);
  f("success", success_);
  f("true_reward", true_reward_);
}

void StepStore::save(torch::serialize::OutputArchive& archive) {
  each_tensor([&](const char* key, torch::Tensor& t) { archive.write(key, t); });
}

void StepStore::load(torch::serialize::InputArchive& archive, int64_t stored) {
  each_tensor([&](const char* key, torch::Tensor& t) {
    torch::Tensor v;
    archive.read(key, v);
    t.copy_(v);
  });
  if (!packed_) return;
  std::vector<uint8_t> chw(frame_bytes());
  for (int64_t slot = 0; slot < stored; ++slot) {
    render(slot, chw.data());
    keep_frame(slot, chw.data());
  }
}

}  // namespace erlvlm::train

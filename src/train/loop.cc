// The online loop of Algorithm 1 (see include/erlvlm/train/train.h), its checkpoints and resume,
// and evaluation of a run. The only translation unit of the module that includes libtorch.
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/image.h"
#include "erlvlm/core/progress.h"
#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/reward/archive_file.h"
#include "erlvlm/reward/config.h"
#include "erlvlm/reward/dataset.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/reward/trainer.h"
#include "erlvlm/rl/replay_buffer.h"
#include "erlvlm/rl/sac.h"
#include "erlvlm/teacher/teacher.h"
#include "erlvlm/train/frame_store.h"
#include "erlvlm/train/run_dir.h"
#include "erlvlm/train/train.h"

namespace erlvlm::train {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

enum class Method { ErlVlm, Rbrl, RlVlmF, EnvReward };
Method method_from(const std::string& name) {
  if (name == "rl-vlm-f") return Method::RlVlmF;
  if (name == "env-reward") return Method::EnvReward;
  if (name == "rbrl") return Method::Rbrl;
  if (name == "erl-vlm") return Method::ErlVlm;
  throw Error("internal: method " + name + " passed the schema");
}

// The run's random streams, each from its own seed derived from the run's `seed`. The numbers
// are the ones earlier versions used, so a run's streams (and results) stay as they were.
enum class Stream : uint64_t { SeedActions = 1, SegmentSampling = 2, Agent = 3, RewardInit = 4, RewardFit = 5 };
uint64_t derive_seed(uint64_t seed, Stream stream) { return seed * 7 + static_cast<uint64_t>(stream); }
// Each feedback session's fit and synthetic teacher step their seed by these (as before, too).
constexpr uint64_t kSessionFitSeedStride = 104729, kSessionTeacherSeedStride = 7919;
constexpr uint64_t kEpisodeSeedStride = 1000003;
constexpr uint64_t kEvalSeedOffset = 500000;
// Learned rewards of new steps are computed this many frames at a time (and at each episode's
// end): batch-1 inference of the paper's CNN ensemble cost ~1.8 ms a step here, a batch ~0.4 ms
// a frame. Until then the steps' transitions are not sampled (rl::ReplayBuffer::add_pending):
// at most this many of the buffer's newest, against >= 10,000 stored when SAC's updates start
// (a buffer under 200 slots, as in short test runs, waits for half its size at most).
constexpr int64_t kStepRewardBatch = 100;

std::string rng_text(const std::mt19937_64& rng) {
  std::ostringstream s;
  s << rng;
  return s.str();
}
void rng_from_text(std::mt19937_64& rng, const std::string& text) {
  std::istringstream s(text);
  s >> rng;
  if (!s) throw Error("checkpoint: unreadable RNG state");
}

// One value of a checkpoint's state.json: how it is written and read back. The loop lists its
// state once (Loop::checkpoint_fields) and both save and load walk that list.
struct StateField {
  const char* key;
  std::function<json()> save;
  std::function<void(const json&)> load;
  bool required = true;  // false: absent from older checkpoints, which keep the default
};

template <typename T>
StateField plain_field(const char* key, T& value, bool required = true) {
  return {key, [&value] { return json(value); }, [&value](const json& j) { value = j.get<T>(); }, required};
}

// Several values as one JSON array, in order (older checkpoints wrote them so).
template <typename... T>
StateField array_field(const char* key, bool required, T&... values) {
  return {key, [&values...] { return json::array({json(values)...}); },
          [&values...](const json& j) {
            size_t i = 0;
            ((values = j.at(i++).template get<T>()), ...);
          },
          required};
}

StateField rng_field(const char* key, std::mt19937_64& rng) {
  return {key, [&rng] { return json(rng_text(rng)); }, [&rng](const json& j) { rng_from_text(rng, j.get<std::string>()); }};
}

std::string value_text(const Config& c, const ConfigKey& k) {
  std::ostringstream s;
  switch (k.type) {
    case ConfigType::Bool: s << (c.get_bool(k.key) ? "true" : "false"); break;
    case ConfigType::Int: s << c.get_int(k.key); break;
    case ConfigType::Double: s << c.get_double(k.key); break;
    case ConfigType::String: s << c.get_string(k.key); break;
    case ConfigType::StringList:
      for (const auto& v : c.get_string_list(k.key)) s << v << ",";
      break;
    case ConfigType::DoubleList:
      for (double v : c.get_double_list(k.key)) s << v << ",";
      break;
  }
  return s.str();
}

// Frame of an env render into a CHW uint8 slot.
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

// A CSV cell: 6 significant digits, empty for NaN.
std::string csv_number(double v) {
  if (std::isnan(v)) return std::string();
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return std::string(b);
}

// Runs f and adds its wall time to `seconds`.
template <typename F>
void timed(double& seconds, F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string optimizer_bytes(torch::optim::Optimizer& opt) {
  torch::serialize::OutputArchive a;
  opt.save(a);
  std::ostringstream s;
  a.save_to(s);
  return s.str();
}
void optimizer_from_bytes(torch::optim::Optimizer& opt, const std::string& bytes) {
  if (bytes.empty()) return;
  torch::serialize::InputArchive a;
  std::istringstream s(bytes);
  a.load_from(s);
  opt.load(a);
}

rl::SacSettings sac_settings_from(const Config& c) {
  rl::SacSettings s;
  s.hidden = c.get_int("sac.hidden");
  s.hidden_layers = c.get_int("sac.layers");
  s.batch_size = c.get_int("sac.batch_size");
  s.lr = c.get_double("sac.lr");
  s.init_temperature = c.get_double("sac.init_temperature");
  return s;
}

// Every phase computes on OpenMP's threads (`threads` of them): the CNN reward model's
// convolutions on oneDNN, and the SAC and k-NN matrix products on oneDNN's sgemm (rl/dense.h).
// OpenBLAS keeps one thread, so the two pools never oversubscribe the cores. Batch-1 reward
// inference at each step runs on one core (RewardEnsemble::all_member_rewards).
void use_compute_threads(int threads) { reward::set_compute_threads(threads, -1); }

// Everything the loop keeps per stored step, indexed like the replay buffer's slots.
struct StepStore {
  torch::Tensor frames;       // [cap, 3, S, S] uint8 (store_frames) or undefined
  torch::Tensor states;       // [cap, state_dim] float64: set_state + render re-renders the frame
  torch::Tensor episode;      // [cap] int64
  torch::Tensor ep_step;      // [cap] int64: 0 = the first step of its episode
  torch::Tensor progress;     // [cap] float64, in [0, 1]
  torch::Tensor success;      // [cap] uint8
  torch::Tensor true_reward;  // [cap] float64
  // Its tensors by archive name, listed once for save and load.
  template <typename F>
  void each(F&& f) {
    if (frames.defined()) f("frames", frames);
    f("states", states);
    f("episode", episode);
    f("ep_step", ep_step);
    f("progress", progress);
    f("success", success);
    f("true_reward", true_reward);
  }
  void save(torch::serialize::OutputArchive& a) {
    each([&](const char* key, torch::Tensor& t) { a.write(key, t); });
  }
  void load(torch::serialize::InputArchive& a) {
    each([&](const char* key, torch::Tensor& t) {
      torch::Tensor v;
      a.read(key, v);
      t.copy_(v);
    });
  }
};

class Loop {
 public:
  Loop(const Config& config, const TrainOptions& options, RunDir run);
  TrainResult run();
  // For evaluate_run: load the checkpoint only.
  void load_for_eval();
  // learned_return: also render each step and sum the learned reward (NaN otherwise).
  EvalResult evaluate(int episodes, const std::string& record_dir, bool progress, bool learned_return = true);
  void write_expert_curve(const fs::path& path);

 private:
  bool learned() const { return method_ != Method::EnvReward; }
  bool preferences() const { return method_ == Method::RlVlmF; }
  void frame_of(int64_t slot, uint8_t* chw);
  void render_slot(int64_t slot, uint8_t* chw);  // from the stored simulator state
  // Keeps a step's frame (raw or compressed, as configured); the first one this process keeps
  // is also the reward model's reference frame (RewardEnsemble::set_reference_frame), given
  // again to an ensemble that lacks it (a resume loads a new one after re-rendering the frames).
  void keep_frame(int64_t slot, const uint8_t* chw);
  void give_reference_frame();
  std::vector<uint8_t> reference_frame_;
  Image image_of(int64_t slot);
  float reward_of_frame(const uint8_t* chw);
  // Slot in pending_frames_ for the next step's frame; reward_pending_steps() computes the
  // learned rewards of the pending steps, gives them to the replay buffer, returns their sum.
  uint8_t* next_pending_frame();
  double reward_pending_steps();
  teacher::Segment segment_at(int64_t end_slot, std::vector<std::vector<uint8_t>>* pngs);
  std::vector<int64_t> sample_segment_ends(int64_t count);
  int64_t queries_to_ask() const;  // this session's: reward_batch, or what is left of max_feedback
  // The VLM teacher, or a synthetic one seeded for this session (kept in `synthetic`).
  teacher::Teacher& teacher_for_session(std::unique_ptr<teacher::Teacher>& synthetic);
  void rating_session();
  void preference_session();
  // Counts a teacher's answer against the budget; false for a failure (never rated).
  template <typename Answer>
  bool count_answer(const Answer& a);
  // Warns when a session's answers all failed; after max_empty_sessions such sessions in a row,
  // throws (a run learning from nothing would spend its whole schedule for no result).
  template <typename Answer>
  void check_usable_answers(const std::vector<Answer>& answers);
  int64_t empty_sessions_ = 0;  // feedback sessions in a row without a usable answer
  // Writes a segment's frames as images/<row>_<tag><h>.png and into dest[row]; the paths.
  json keep_segment(const teacher::Segment& seg, int64_t row, const std::string& tag, torch::Tensor& dest);
  int64_t fit_reward();  // the passes it ran (0: nothing to learn from yet)
  void relabel();
  void reset_critic();  // PEBBLE's: a fresh critic, then reset_update SAC updates
  void feedback_round();
  std::string answer_counts_text() const;
  void write_metrics_row(const EvalResult& eval);
  double last_evaluated_success() const;  // metrics.csv's last eval_success (NaN: none yet)
  // Every counter, stream and running sum a checkpoint's state.json holds, listed once.
  std::vector<StateField> checkpoint_fields();
  void save_checkpoint();
  void write_checkpoint(const fs::path& tmp);  // into tmp, then swapped in as checkpoints/latest
  void load_checkpoint(const fs::path& dir);
  // The files a run starts with (config.yaml first: it marks the folder as a run). `replace`:
  // all of them; else only those missing (a run killed while starting them).
  void write_start_files(bool replace);
  void check_resume_config();
  std::unique_ptr<teacher::Teacher> session_teacher();
  // metrics.csv, a column each: its name and its cell in a row. The header and every row come
  // from this one list; columns are only ever added at the end (a resume upgrades older files).
  struct MetricsColumn {
    std::string name;
    std::function<std::string(const EvalResult&)> value;
  };
  std::vector<MetricsColumn> metrics_columns() const;
  std::string metrics_header() const;
  static std::string sessions_header();

  Config config_;
  TrainOptions options_;
  RunDir run_;
  Method method_;
  int64_t image_size_, H_, capacity_, state_dim_ = 0, num_classes_;
  bool store_frames_;
  std::unique_ptr<CompressedFrames> packed_frames_;  // compress_frames: the frames, instead of store_.frames
  uint64_t seed_;
  std::unique_ptr<env::Env> env_, eval_env_, render_env_;
  std::unique_ptr<teacher::Teacher> vlm_teacher_, truth_;
  std::unique_ptr<rl::ReplayBuffer> buffer_;
  std::unique_ptr<rl::SacAgent> agent_;
  std::unique_ptr<reward::RewardEnsemble> ensemble_;
  std::string reward_opt_;  // the reward optimiser's state between sessions
  StepStore store_;
  // The rating dataset in memory: [max_feedback, H, 3, S, S].
  torch::Tensor rated_frames_, pref_b_frames_;
  std::vector<int64_t> rated_labels_;
  std::mt19937_64 action_rng_, sample_rng_;

  // Counters (checkpointed).
  int64_t step_ = 0, episode_ = 0, sessions_ = 0, queries_spent_ = 0, queries_failed_ = 0;
  int64_t truth_total_ = 0, truth_correct_ = 0, metric_rows_ = 0, session_rows_ = 0, next_save_ = 0, budget_used_ = 0;
  std::vector<int64_t> class_counts_;
  std::map<std::string, int64_t> failures_;
  double reward_acc_ = NAN, wall_before_ = 0;
  int64_t fit_passes_ = 0;  // passes of the last fit
  // Wall seconds spent in each phase, whole run (the rest is env steps, renders, SAC updates).
  struct PhaseSeconds {
    double session = 0, fit = 0, relabel = 0, eval = 0;
  } phase_s_;
  double r_shift_ = 0, r_scale_ = 1;  // reward_normalize: r = (raw - shift) * scale
  torch::Tensor pending_frames_;      // [step_reward_batch_, 3, S, S] uint8: frames of unrewarded steps
  int64_t step_reward_batch_ = 1;
  // Training episodes since the last metrics row.
  int64_t row_episodes_ = 0, row_successes_ = 0;
  double row_learned_ = 0, row_true_ = 0;
  // SAC's updates since the last metrics row (PEBBLE's included: their reward is the intrinsic
  // one): sums of their statistics, for the row's means. A policy that loses what it learned
  // shows there first (its temperature, entropy, the critic's loss).
  struct SacRow {
    int64_t updates = 0;
    double critic_loss = 0, actor_loss = 0, entropy = 0, batch_reward = 0;
    void add(const rl::SacStats& s) {
      ++updates, critic_loss += s.critic_loss, actor_loss += s.actor_loss, entropy += s.entropy,
          batch_reward += s.batch_reward;
    }
  } sac_row_;
  std::chrono::steady_clock::time_point start_;
  int64_t start_step_ = 0;
};

Loop::Loop(const Config& config, const TrainOptions& options, RunDir run)
    : config_(config), options_(options), run_(std::move(run)) {
  method_ = method_from(config_.get_string("method"));
  image_size_ = config_.get_int("image_size");
  H_ = config_.get_int("segment");
  capacity_ = config_.get_int("replay_capacity") > 0 ? config_.get_int("replay_capacity")
                                                     : config_.get_int("num_train_steps");
  if (options_.resume && run_.has_checkpoint() && fs::exists(run_.run_info())) {
    // A resumed run keeps its buffer's size (num_train_steps may have been extended).
    const json info = read_json_file(run_.run_info().string());
    if (!info.contains("replay_capacity") || !info["replay_capacity"].is_number_integer())
      throw Error(run_.run_info().string() + ": no replay_capacity");
    capacity_ = info["replay_capacity"].get<int64_t>();
  }
  store_frames_ = config_.get_bool("store_frames") && learned();
  seed_ = static_cast<uint64_t>(config_.get_int("seed"));
  num_classes_ = config_.get_int("num_ratings");
  class_counts_.assign(preferences() ? 3 : num_classes_, 0);
  use_compute_threads(reward::compute_threads_from(config_));

  env_ = env::make_env(config_);
  eval_env_ = env::make_env(config_);
  if (learned()) render_env_ = env::make_env(config_);
  env_->reset(seed_ * kEpisodeSeedStride);
  state_dim_ = static_cast<int64_t>(env_->state().size());
  const int64_t obs_dim = static_cast<int64_t>(env_->observation_space().size());
  const int64_t act_dim = static_cast<int64_t>(env_->action_space().size());

  action_rng_.seed(derive_seed(seed_, Stream::SeedActions));
  sample_rng_.seed(derive_seed(seed_, Stream::SegmentSampling));
  buffer_ = std::make_unique<rl::ReplayBuffer>(capacity_, obs_dim, act_dim);
  agent_ = std::make_unique<rl::SacAgent>(obs_dim, act_dim, sac_settings_from(config_), derive_seed(seed_, Stream::Agent));
  if (learned()) {
    reward::NetSpec spec = reward::net_spec_from(config_);
    ensemble_ = std::make_unique<reward::RewardEnsemble>(spec, derive_seed(seed_, Stream::RewardInit));
    ensemble_->set_inference_bf16(config_.get_string("reward_infer_precision") == "bf16");
    const int64_t budget = std::max<int64_t>(1, config_.get_int("max_feedback"));
    rated_frames_ = torch::zeros({budget, H_, 3, image_size_, image_size_}, torch::kUInt8);
    step_reward_batch_ = std::clamp<int64_t>(capacity_ / 2, 1, kStepRewardBatch);
    pending_frames_ = torch::zeros({step_reward_batch_, 3, image_size_, image_size_}, torch::kUInt8);
    if (preferences()) pref_b_frames_ = torch::zeros_like(rated_frames_);
  }
  if (store_frames_ && config_.get_bool("compress_frames"))
    packed_frames_ = std::make_unique<CompressedFrames>(capacity_, 3 * image_size_ * image_size_);
  else if (store_frames_)
    store_.frames = torch::zeros({capacity_, 3, image_size_, image_size_}, torch::kUInt8);
  store_.states = torch::zeros({capacity_, state_dim_}, torch::kFloat64);
  store_.episode = torch::full({capacity_}, -1, torch::kInt64);
  store_.ep_step = torch::zeros({capacity_}, torch::kInt64);
  store_.progress = torch::zeros({capacity_}, torch::kFloat64);
  store_.success = torch::zeros({capacity_}, torch::kUInt8);
  store_.true_reward = torch::zeros({capacity_}, torch::kFloat64);

  if (learned()) {
    Config tc = config_;
    tc.set("teacher.cache_dir", (run_.answers()).string(), "run directory");
    if (tc.get_string("teacher.kind") != "synthetic") vlm_teacher_ = teacher::make_teacher(tc);
    Config gt = config_;
    gt.set("teacher.kind", "synthetic", "ground truth");
    gt.set("teacher.label_from", "progress", "ground truth");
    gt.set("teacher.accuracy", "1.0", "ground truth");
    gt.set("teacher.confusion", "[]", "ground truth");
    truth_ = teacher::make_teacher(gt);
  }
}

std::unique_ptr<teacher::Teacher> Loop::session_teacher() {
  // The synthetic teacher's noise stream is seeded per session, so a resumed run hears the same
  // answers as an uninterrupted one.
  Config tc = config_;
  tc.set("teacher.seed", std::to_string(config_.get_int("teacher.seed") + sessions_ * kSessionTeacherSeedStride), "session");
  return teacher::make_teacher(tc);
}

void Loop::frame_of(int64_t slot, uint8_t* chw) {
  const int64_t n = 3 * image_size_ * image_size_;
  if (packed_frames_) {
    packed_frames_->get(slot, chw);
    return;
  }
  if (store_frames_) {
    std::memcpy(chw, store_.frames.data_ptr<uint8_t>() + slot * n, n);
    return;
  }
  render_slot(slot, chw);
}

void Loop::keep_frame(int64_t slot, const uint8_t* chw) {
  const int64_t n = 3 * image_size_ * image_size_;
  if (store_.frames.defined()) std::memcpy(store_.frames.data_ptr<uint8_t>() + slot * n, chw, n);
  if (packed_frames_) packed_frames_->put(slot, chw);
  // The camera is fixed: most of every later frame repeats this one, and the reward CNN
  // computes only what differs from it (the same rewards, bit for bit).
  if (reference_frame_.empty()) reference_frame_.assign(chw, chw + n);
  if (ensemble_ && !ensemble_->has_reference_frame()) give_reference_frame();
}

void Loop::give_reference_frame() {
  if (reference_frame_.empty() || !ensemble_) return;
  ensemble_->set_reference_frame(
      torch::from_blob(reference_frame_.data(), {3, image_size_, image_size_}, torch::kUInt8));
}

void Loop::render_slot(int64_t slot, uint8_t* chw) {
  const double* s = store_.states.data_ptr<double>() + slot * state_dim_;
  render_env_->set_state(std::vector<double>(s, s + state_dim_));
  image_to_chw(render_env_->render(), image_size_, chw);
}

Image Loop::image_of(int64_t slot) {
  std::vector<uint8_t> chw(3 * image_size_ * image_size_);
  frame_of(slot, chw.data());
  return chw_to_image(chw.data(), image_size_);
}

float Loop::reward_of_frame(const uint8_t* chw) {
  auto t = torch::from_blob(const_cast<uint8_t*>(chw), {1, 3, image_size_, image_size_}, torch::kUInt8);
  return ensemble_->mean_rewards(t).item<float>();
}

uint8_t* Loop::next_pending_frame() {
  const int64_t n = buffer_->pending();
  if (n >= step_reward_batch_) throw Error("internal: step frames pending beyond their batch");
  return pending_frames_.data_ptr<uint8_t>() + n * pending_frames_[0].numel();
}

double Loop::reward_pending_steps() {
  const int64_t n = buffer_->pending();
  if (n == 0) return 0;
  auto raw = ensemble_->mean_rewards(pending_frames_.slice(0, 0, n), step_reward_batch_);
  auto r = ((raw.to(torch::kFloat64) - r_shift_) * r_scale_).to(torch::kFloat32).contiguous();
  buffer_->set_pending_rewards(r.data_ptr<float>(), n);
  return r.sum().item<double>();
}

std::vector<int64_t> Loop::sample_segment_ends(int64_t count) {
  const int64_t n = buffer_->size();
  const int64_t* ep_step = store_.ep_step.data_ptr<int64_t>();
  int64_t valid = 0;
  for (int64_t i = 0; i < n; ++i) valid += ep_step[i] >= H_ - 1;
  if (valid == 0) throw Error("no stored segment of " + std::to_string(H_) + " steps to rate yet");
  std::uniform_int_distribution<int64_t> pick(0, n - 1);
  std::vector<int64_t> ends;
  while (static_cast<int64_t>(ends.size()) < count) {
    int64_t s = pick(sample_rng_);
    if (ep_step[s] >= H_ - 1) ends.push_back(s);
  }
  return ends;
}

teacher::Segment Loop::segment_at(int64_t end, std::vector<std::vector<uint8_t>>* pngs) {
  teacher::Segment seg;
  double ret = 0;
  for (int64_t h = H_ - 1; h >= 0; --h) {
    int64_t slot = (end - h + capacity_) % capacity_;
    seg.frames.push_back(image_of(slot));
    seg.progress.push_back(store_.progress.data_ptr<double>()[slot]);
    seg.success.push_back(store_.success.data_ptr<uint8_t>()[slot] != 0);
    ret += store_.true_reward.data_ptr<double>()[slot];
    if (pngs) pngs->push_back(encode_png(seg.frames.back()));
  }
  seg.env_return = ret;
  return seg;
}

template <typename Answer>
bool Loop::count_answer(const Answer& a) {
  ++queries_spent_;
  if (a.counted_against_budget) ++budget_used_;
  if (a.ok()) return true;
  ++queries_failed_;
  ++failures_[teacher::failure_name(a.failure)];
  return false;
}

json Loop::keep_segment(const teacher::Segment& seg, int64_t row, const std::string& tag, torch::Tensor& dest) {
  const int64_t frame_bytes = 3 * image_size_ * image_size_;
  json paths = json::array();
  for (int64_t h = 0; h < H_; ++h) {
    char name[64];
    std::snprintf(name, sizeof name, "images/%06lld_%s%02lld.png", static_cast<long long>(row), tag.c_str(),
                  static_cast<long long>(h));
    save_png((run_.root() / name).string(), seg.frames[h]);
    paths.push_back(name);
    image_to_chw(seg.frames[h], image_size_, dest.data_ptr<uint8_t>() + (row * H_ + h) * frame_bytes);
  }
  return paths;
}

int64_t Loop::queries_to_ask() const {
  return std::min(config_.get_int("reward_batch"), config_.get_int("max_feedback") - queries_spent_);
}

teacher::Teacher& Loop::teacher_for_session(std::unique_ptr<teacher::Teacher>& synthetic) {
  if (vlm_teacher_) return *vlm_teacher_;
  synthetic = session_teacher();
  return *synthetic;
}

void Loop::rating_session() {
  const int64_t ask = queries_to_ask();
  if (ask <= 0) return;
  auto ends = sample_segment_ends(ask);
  std::vector<teacher::Segment> segs;
  for (auto e : ends) segs.push_back(segment_at(e, nullptr));
  std::unique_ptr<teacher::Teacher> synthetic;
  teacher::Teacher& t = teacher_for_session(synthetic);
  auto answers = t.rate(segs);
  auto truths = truth_->rate(segs);
  std::string lines;
  for (size_t i = 0; i < answers.size(); ++i) {
    const auto& a = answers[i];
    if (!count_answer(a)) continue;
    const int64_t row = static_cast<int64_t>(rated_labels_.size());
    json j;
    j["frames"] = keep_segment(segs[i], row, "", rated_frames_);
    j["rating"] = *a.rating;
    j["teacher"] = t.name();
    if (!a.analysis().empty()) j["text"] = a.analysis();
    j["step"] = step_;
    j["progress"] = segs[i].progress.back();
    if (truths[i].ok()) {
      j["true_rating"] = *truths[i].rating;
      ++truth_total_;
      truth_correct_ += *truths[i].rating == *a.rating;
    }
    lines += j.dump() + "\n";
    rated_labels_.push_back(*a.rating);
    ++class_counts_[*a.rating];
  }
  // Persist before fitting: a crash after this point loses no rating.
  append_text(run_.ratings(), lines);
  ++sessions_;
  check_usable_answers(answers);
}

void Loop::preference_session() {
  const int64_t ask = queries_to_ask();
  if (ask <= 0) return;
  auto ends = sample_segment_ends(2 * ask);
  std::vector<teacher::Segment> first, second;
  for (int64_t i = 0; i < ask; ++i) {
    first.push_back(segment_at(ends[2 * i], nullptr));
    second.push_back(segment_at(ends[2 * i + 1], nullptr));
  }
  std::unique_ptr<teacher::Teacher> synthetic;
  teacher::Teacher& t = teacher_for_session(synthetic);
  auto answers = t.compare(first, second);
  std::string lines;
  for (size_t i = 0; i < answers.size(); ++i) {
    const auto& a = answers[i];
    if (!count_answer(a)) continue;
    const int64_t row = static_cast<int64_t>(rated_labels_.size());
    json j;
    j["frames_a"] = keep_segment(first[i], row, "a", rated_frames_);
    j["frames_b"] = keep_segment(second[i], row, "b", pref_b_frames_);
    j["preference"] = *a.preference;
    j["teacher"] = t.name();
    j["step"] = step_;
    // Ground truth: the higher final progress (success first), as the synthetic teacher.
    auto score = [](const teacher::Segment& s) { return s.success.back() ? 2.0 : s.progress.back(); };
    double sa = score(first[i]), sb = score(second[i]);
    int truth = sa == sb ? -1 : (sa > sb ? 0 : 1);
    j["true_preference"] = truth;
    if (truth >= 0 && *a.preference >= 0) {
      ++truth_total_;
      truth_correct_ += truth == *a.preference;
    }
    lines += j.dump() + "\n";
    rated_labels_.push_back(*a.preference);
    ++class_counts_[*a.preference < 0 ? 2 : *a.preference];
  }
  append_text(run_.preferences(), lines);
  ++sessions_;
  check_usable_answers(answers);
}

template <typename Answer>
void Loop::check_usable_answers(const std::vector<Answer>& answers) {
  std::map<std::string, int64_t> failed;
  for (const auto& a : answers)
    if (!a.ok()) ++failed[teacher::failure_name(a.failure)];
  int64_t total = 0;
  std::string kinds;
  for (const auto& [name, n] : failed) total += n, kinds += (kinds.empty() ? "" : ", ") + name + " x" + std::to_string(n);
  if (answers.empty() || total < static_cast<int64_t>(answers.size())) {
    empty_sessions_ = 0;
    return;
  }
  ++empty_sessions_;
  const std::string what = "the feedback session at step " + std::to_string(step_) + " got no usable answer (" +
                           std::to_string(answers.size()) + " queries failed: " + kinds + ")";
  const int64_t limit = config_.get_int("max_empty_sessions");
  if (limit > 0 && empty_sessions_ >= limit)
    throw Error(what + ", the " + std::to_string(empty_sessions_) + "th in a row: stopping (max_empty_sessions=" +
                std::to_string(limit) + "); fix the teacher, then resume with --resume " + run_.root().string());
  std::fprintf(stderr, "\nerlvlm: warning: %s; the reward learns nothing from it\n", what.c_str());
}

int64_t Loop::fit_reward() {
  const int64_t m = static_cast<int64_t>(rated_labels_.size());
  if (m == 0) return 0;
  reward::FitSettings fs_ = reward::fit_settings_from(config_);
  fs_.seed = derive_seed(seed_, Stream::RewardFit) + static_cast<uint64_t>(sessions_) * kSessionFitSeedStride;
  reward::RewardTrainer trainer(*ensemble_, fs_);
  optimizer_from_bytes(trainer.optimizer(), reward_opt_);
  int64_t passes = 0;
  if (preferences()) {
    int usable = 0;
    for (auto p : rated_labels_) usable += p >= 0;
    if (usable > 0) {
      auto summary = trainer.fit_preferences(rated_frames_.slice(0, 0, m), pref_b_frames_.slice(0, 0, m), rated_labels_);
      reward_acc_ = summary.last().accuracy;
      fit_passes_ = passes = static_cast<int64_t>(summary.passes.size());
    }
  } else {
    reward::RatedSegments data;
    data.frames = rated_frames_.slice(0, 0, m);
    data.labels = rated_labels_;
    data.num_classes = num_classes_;
    auto summary = trainer.fit(data);
    reward_acc_ = summary.last().accuracy;
    fit_passes_ = passes = static_cast<int64_t>(summary.passes.size());
  }
  reward_opt_ = optimizer_bytes(trainer.optimizer());
  return passes;
}

void Loop::reset_critic() {
  agent_->reset_critic();
  for (int64_t i = 0; i < config_.get_int("reset_update"); ++i) sac_row_.add(agent_->update(*buffer_, step_));
}

void Loop::relabel() {
  const int64_t batch = config_.get_int("reward_infer_batch");
  if (!learned()) {
    buffer_->relabel([&](const torch::Tensor& slots) { return store_.true_reward.index_select(0, slots).to(torch::kFloat32); },
                     batch);
    return;
  }
  buffer_->relabel(
      [&](const torch::Tensor& slots) {
        if (store_.frames.defined()) return ensemble_->mean_rewards(store_.frames.index_select(0, slots), batch);
        auto frames = torch::empty({slots.size(0), 3, image_size_, image_size_}, torch::kUInt8);
        const int64_t n = 3 * image_size_ * image_size_;
        const int64_t* slot = slots.data_ptr<int64_t>();
        uint8_t* out = frames.data_ptr<uint8_t>();
        // Decoding runs on every core (bench_train's BM_Relabel times this path); rendering has
        // one EGL context, so it stays on this thread.
        if (packed_frames_) {
          packed_frames_->get_many(slot, slots.size(0), out);
        } else {
          for (int64_t i = 0; i < slots.size(0); ++i) frame_of(slot[i], out + i * n);
        }
        return ensemble_->mean_rewards(frames, batch);
      },
      batch);
  if (config_.get_bool("reward_normalize") && buffer_->size() > 1) {
    auto r = buffer_->rewards();  // a view: normalised in place
    r_shift_ = r.mean().item<double>();
    r_scale_ = 1.0 / std::max(r.std().item<double>(), 1e-6);
    r.sub_(r_shift_).mul_(r_scale_);
  }
}

EvalResult Loop::evaluate(int episodes, const std::string& record_dir, bool show, bool learned_return) {
  EvalResult r;
  r.episodes = episodes;
  r.checkpoint_step = step_;
  const int64_t obs_dim = static_cast<int64_t>(env_->observation_space().size());
  const int64_t act_dim = static_cast<int64_t>(env_->action_space().size());
  std::vector<float> obs(obs_dim), act(act_dim);
  std::vector<double> act_d(act_dim);
  std::vector<uint8_t> chw(3 * image_size_ * image_size_);
  learned_return = learned_return && learned();
  Progress progress("eval", episodes, show);
  for (int e = 0; e < episodes; ++e) {
    const auto& o = eval_env_->reset(seed_ * kEpisodeSeedStride + kEvalSeedOffset + static_cast<uint64_t>(e));
    std::copy(o.begin(), o.end(), obs.begin());
    bool success = false, done = false;
    double ret = 0, learned_ret = 0;
    int t = 0;
    while (!done) {
      agent_->act(obs.data(), act.data(), false);
      std::copy(act.begin(), act.end(), act_d.begin());
      const auto& sr = eval_env_->step(act_d);
      success = success || sr.info.success;
      ret += sr.reward;
      done = sr.truncated || sr.terminated;
      std::copy(sr.observation.begin(), sr.observation.end(), obs.begin());
      if (learned_return || !record_dir.empty()) {
        Image img = eval_env_->render();
        if (learned_return) {
          image_to_chw(img, image_size_, chw.data());
          learned_ret += reward_of_frame(chw.data());
        }
        if (!record_dir.empty()) {
          char name[64];
          std::snprintf(name, sizeof name, "episode_%03d/frame_%04d.png", e, t);
          fs::create_directories((fs::path(record_dir) / name).parent_path());
          save_png((fs::path(record_dir) / name).string(), img);
        }
      }
      ++t;
    }
    r.success_rate += success;
    r.mean_true_return += ret;
    r.mean_learned_return += learned_ret;
    progress.update(e + 1);
  }
  progress.finish();
  r.success_rate /= std::max(1, episodes);
  r.mean_true_return /= std::max(1, episodes);
  r.mean_learned_return = learned_return ? r.mean_learned_return / std::max(1, episodes) : NAN;
  return r;
}

void Loop::write_expert_curve(const fs::path& path) {
  // Figure 15 of the paper: the learned reward along an expert trajectory against ground truth.
  const auto& o0 = eval_env_->reset(seed_ * kEpisodeSeedStride + kEvalSeedOffset);
  std::vector<double> obs(o0.begin(), o0.end());
  const double goal = config_.get_double("progress_goal");
  double p_start = NAN;
  std::string csv = "t,progress,success,true_reward,learned_reward\n";
  std::vector<uint8_t> chw(3 * image_size_ * image_size_);
  bool done = false;
  for (int t = 0; !done; ++t) {
    const auto& sr = eval_env_->step(eval_env_->expert_action(obs));
    obs = sr.observation;
    if (std::isnan(p_start)) p_start = sr.info.progress;
    double p = goal != p_start ? std::clamp((sr.info.progress - p_start) / (goal - p_start), 0.0, 1.0) : 0.0;
    double lr = NAN;
    if (learned()) {
      image_to_chw(eval_env_->render(), image_size_, chw.data());
      lr = reward_of_frame(chw.data());
    }
    char line[160];
    std::snprintf(line, sizeof line, "%d,%.6f,%d,%.6f,%.6f\n", t, p, sr.info.success ? 1 : 0, sr.reward, lr);
    csv += line;
    done = sr.truncated || sr.terminated;
  }
  write_file_atomic(path.string(), csv);
}

std::vector<Loop::MetricsColumn> Loop::metrics_columns() const {
  const auto num = csv_number;
  const auto count = [](int64_t v) { return std::to_string(v); };
  const auto seconds_here = [this] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); };
  const auto per_episode = [this](double sum) { return row_episodes_ ? sum / static_cast<double>(row_episodes_) : NAN; };
  const auto per_update = [this](double sum) { return sac_row_.updates ? sum / static_cast<double>(sac_row_.updates) : NAN; };
  using Eval = const EvalResult&;
  std::vector<MetricsColumn> c = {
      {"step", [=](Eval) { return count(step_); }},
      {"episodes", [=](Eval) { return count(episode_); }},
      {"train_return_learned", [=](Eval) { return num(learned() ? per_episode(row_learned_) : NAN); }},
      {"train_return_true", [=](Eval) { return num(per_episode(row_true_)); }},
      {"train_success", [=](Eval) { return num(per_episode(static_cast<double>(row_successes_))); }},
      {"eval_success", [=](Eval e) { return num(e.success_rate); }},
      {"eval_return_true", [=](Eval e) { return num(e.mean_true_return); }},
      {"eval_return_learned", [=](Eval e) { return num(learned() ? e.mean_learned_return : NAN); }},
      {"ratings", [=](Eval) { return count(static_cast<int64_t>(rated_labels_.size())); }},
  };
  const std::vector<std::string> classes = preferences() ? std::vector<std::string>{"pref_first", "pref_second", "pref_unsure"}
                                                         : std::vector<std::string>{};
  for (size_t k = 0; k < class_counts_.size(); ++k)
    c.push_back({preferences() ? classes[k] : "rated_" + std::to_string(k), [=](Eval) { return count(class_counts_[k]); }});
  const std::vector<MetricsColumn> rest = {
      {"reward_acc", [=](Eval) { return num(reward_acc_); }},
      {"fit_passes", [=](Eval) { return count(fit_passes_); }},
      {"teacher_acc", [=](Eval) { return num(truth_total_ ? static_cast<double>(truth_correct_) / truth_total_ : NAN); }},
      {"queries_spent", [=](Eval) { return count(queries_spent_); }},
      {"queries_failed", [=](Eval) { return count(queries_failed_); }},
      {"sessions", [=](Eval) { return count(sessions_); }},
      {"wall_s", [=](Eval) { return num(wall_before_ + seconds_here()); }},
      {"steps_per_s", [=](Eval) { const double s = seconds_here(); return num(s > 0 ? (step_ - start_step_) / s : NAN); }},
      {"session_s", [=](Eval) { return num(phase_s_.session); }},
      {"fit_s", [=](Eval) { return num(phase_s_.fit); }},
      {"relabel_s", [=](Eval) { return num(phase_s_.relabel); }},
      {"eval_s", [=](Eval) { return num(phase_s_.eval); }},
      {"sac_updates", [=](Eval) { return count(sac_row_.updates); }},
      {"critic_loss", [=](Eval) { return num(per_update(sac_row_.critic_loss)); }},
      {"actor_loss", [=](Eval) { return num(per_update(sac_row_.actor_loss)); }},
      {"actor_entropy", [=](Eval) { return num(per_update(sac_row_.entropy)); }},
      {"alpha", [=](Eval) { return num(agent_->alpha()); }},
      {"batch_reward", [=](Eval) { return num(per_update(sac_row_.batch_reward)); }},
  };
  c.insert(c.end(), rest.begin(), rest.end());
  return c;
}

std::string Loop::metrics_header() const {
  std::string h;
  for (const auto& c : metrics_columns()) h += (h.empty() ? "" : ",") + c.name;
  return h + "\n";
}

std::string Loop::sessions_header() {
  return "step,ratings,fit_passes,fit_s,relabel_frames,relabel_s,session_s,reward_acc\n";
}

// One feedback round of Algorithm 1: a session, a fit on the whole dataset, the relabelling of
// the whole buffer. With a learned reward its costs go to sessions.csv, a row per round (the
// fit's segment-passes are ratings x fit_passes).
void Loop::feedback_round() {
  const PhaseSeconds before = phase_s_;
  int64_t passes = 0;
  if (learned()) {
    timed(phase_s_.session, [&] { preferences() ? preference_session() : rating_session(); });
    timed(phase_s_.fit, [&] { passes = fit_reward(); });
  }
  timed(phase_s_.relabel, [&] { relabel(); });
  if (!learned()) return;
  std::string row = std::to_string(step_) + "," + std::to_string(rated_labels_.size()) + "," +
                    std::to_string(passes) + "," + csv_number(phase_s_.fit - before.fit) + "," +
                    std::to_string(buffer_->size()) + "," + csv_number(phase_s_.relabel - before.relabel) + "," +
                    csv_number(phase_s_.session - before.session) + "," + csv_number(reward_acc_) + "\n";
  append_text(run_.sessions(), row);
  ++session_rows_;
}

// The dataset's answers per class for the progress line, e.g. " (360/0/0)" (preferences: first /
// second / unsure): ratings all of one class (or preferences all unsure) give the learned
// reward nothing to tell apart, which the line shows from the first session on.
std::string Loop::answer_counts_text() const {
  int64_t total = 0;
  std::string counts;
  for (size_t c = 0; c < class_counts_.size(); ++c) {
    total += class_counts_[c];
    counts += (c ? "/" : "") + std::to_string(class_counts_[c]);
  }
  return total > 0 ? " (" + counts + ")" : "";
}

void Loop::write_metrics_row(const EvalResult& ev) {
  std::string row;
  for (const auto& c : metrics_columns()) row += (row.empty() ? "" : ",") + c.value(ev);
  row += "\n";
  append_text(run_.metrics(), row);
  ++metric_rows_;
  row_episodes_ = row_successes_ = 0;
  row_learned_ = row_true_ = 0;
  sac_row_ = {};
}

std::vector<StateField> Loop::checkpoint_fields() {
  constexpr bool kOptional = false;
  return {
      plain_field("step", step_),
      plain_field("episode", episode_),
      plain_field("sessions", sessions_),
      plain_field("queries_spent", queries_spent_),
      plain_field("queries_failed", queries_failed_),
      plain_field("budget_used", budget_used_),
      plain_field("truth_total", truth_total_),
      plain_field("truth_correct", truth_correct_),
      plain_field("metric_rows", metric_rows_),
      plain_field("session_rows", session_rows_, kOptional),  // older checkpoints: no sessions.csv
      plain_field("next_save", next_save_),
      plain_field("class_counts", class_counts_),
      plain_field("failures", failures_),
      plain_field("labels", rated_labels_),
      {"reward_acc", [this] { return std::isnan(reward_acc_) ? json(nullptr) : json(reward_acc_); },
       [this](const json& j) { reward_acc_ = j.is_null() ? NAN : j.get<double>(); }},
      plain_field("fit_passes", fit_passes_, kOptional),
      array_field("phase_s", kOptional, phase_s_.session, phase_s_.fit, phase_s_.relabel, phase_s_.eval),
      {"wall_s", [this] { return json(wall_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count()); },
       [this](const json& j) { wall_before_ = j.get<double>(); }},
      array_field("row", true, row_episodes_, row_successes_, row_learned_, row_true_),
      // Checkpoints from before the SAC columns have none: that row's means start at the resume.
      array_field("sac_row", kOptional, sac_row_.updates, sac_row_.critic_loss, sac_row_.actor_loss, sac_row_.entropy,
                  sac_row_.batch_reward),
      array_field("reward_norm", true, r_shift_, r_scale_),
      rng_field("action_rng", action_rng_),
      rng_field("sample_rng", sample_rng_),
      rng_field("agent_rng", agent_->rng()),
  };
}

double Loop::last_evaluated_success() const {
  std::ifstream in(run_.metrics());
  std::string line;
  if (!std::getline(in, line)) return NAN;
  std::vector<std::string> columns;
  std::stringstream header(line);
  for (std::string c; std::getline(header, c, ',');) columns.push_back(c);
  const auto col = std::find(columns.begin(), columns.end(), "eval_success") - columns.begin();
  double last = NAN;
  while (std::getline(in, line)) {
    std::stringstream row(line);
    std::string cell;
    for (std::ptrdiff_t i = 0; i <= col && std::getline(row, cell, ','); ++i) {
    }
    if (!cell.empty()) last = std::strtod(cell.c_str(), nullptr);
  }
  return last;
}

void Loop::save_checkpoint() {
  const fs::path tmp = run_.checkpoints() / ".tmp";
  try {
    write_checkpoint(tmp);
  } catch (...) {  // a full disk: the last complete checkpoint stays, the partial one goes
    std::error_code ec;
    fs::remove_all(tmp, ec);
    throw;
  }
}

void Loop::write_checkpoint(const fs::path& tmp) {
  const fs::path latest = run_.checkpoints() / "latest", old = run_.checkpoints() / ".old";
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  torch::serialize::OutputArchive a;
  {
    torch::serialize::OutputArchive ag, buf, st;
    agent_->save(ag);
    buffer_->save(buf);
    store_.save(st);
    a.write("agent", ag);
    a.write("buffer", buf);
    a.write("store", st);
  }
  if (learned()) {
    const int64_t m = static_cast<int64_t>(rated_labels_.size());
    a.write("rated_frames", rated_frames_.slice(0, 0, std::max<int64_t>(m, 1)).clone());
    if (preferences()) a.write("pref_b_frames", pref_b_frames_.slice(0, 0, std::max<int64_t>(m, 1)).clone());
    ensemble_->save((tmp / "reward").string());
    write_file_atomic((tmp / "reward_opt.bin").string(), reward_opt_);
  }
  a.write("torch_rng", at::detail::getDefaultCPUGenerator().get_state());
  reward::save_archive_file(a, (tmp / "state.pt").string());
  json j;
  for (const auto& field : checkpoint_fields()) j[field.key] = field.save();
  write_file_atomic((tmp / "state.json").string(), j.dump(1) + "\n");
  // Swap in atomically: latest is always a complete checkpoint (or .old is, during the swap).
  fs::remove_all(old);
  if (fs::exists(latest)) fs::rename(latest, old);
  fs::rename(tmp, latest);
  fs::remove_all(old);
}

void Loop::load_checkpoint(const fs::path& dir) {
  const json j = read_json_file((dir / "state.json").string(), kMaxRatingsFileBytes);
  torch::serialize::InputArchive a;
  reward::load_archive_file(a, (dir / "state.pt").string());
  {
    torch::serialize::InputArchive ag, buf, st;
    a.read("agent", ag);
    a.read("buffer", buf);
    a.read("store", st);
    agent_->load(ag);
    buffer_->load(buf);
    store_.load(st);
  }
  if (packed_frames_) {
    // Compressed frames are not checkpointed (4 GB at the paper's scale): the stored simulator
    // states re-render them exactly (set_state + render is bit-for-bit; tested in env).
    std::vector<uint8_t> chw(3 * image_size_ * image_size_);
    for (int64_t slot = 0; slot < buffer_->size(); ++slot) {
      render_slot(slot, chw.data());
      keep_frame(slot, chw.data());
    }
  }
  for (const auto& field : checkpoint_fields()) {
    const std::string where = (dir / "state.json").string() + ": \"" + field.key + "\"";
    if (!j.contains(field.key)) {
      if (field.required) throw Error(where + " is missing (not a checkpoint of erlvlm?)");
      continue;
    }
    try {
      field.load(j[field.key]);
    } catch (const json::exception& e) {
      throw Error(where + " has the wrong type (" + e.what() + ")");
    }
  }
  const int64_t m = static_cast<int64_t>(rated_labels_.size());
  // A resume may raise max_feedback (the dataset is allocated at the new budget), or lower it
  // to no fewer answers than the dataset already holds.
  if (learned() && m > rated_frames_.size(0))
    throw Error("cannot resume " + run_.root().string() + ": its dataset holds " + std::to_string(m) +
                " answers, more than max_feedback=" + std::to_string(config_.get_int("max_feedback")));
  if (learned()) {
    torch::Tensor f;
    a.read("rated_frames", f);
    if (m > 0) rated_frames_.slice(0, 0, m).copy_(f.slice(0, 0, m));
    if (preferences()) {
      a.read("pref_b_frames", f);
      if (m > 0) pref_b_frames_.slice(0, 0, m).copy_(f.slice(0, 0, m));
    }
    const bool bf16 = ensemble_->inference_bf16();
    *ensemble_ = reward::RewardEnsemble::load((dir / "reward").string());
    ensemble_->set_inference_bf16(bf16);
    give_reference_frame();  // the loaded ensemble has none; the re-rendered frames set it above
    reward_opt_ = read_file((dir / "reward_opt.bin").string());
  }
  torch::Tensor g;
  a.read("torch_rng", g);
  {
    at::Generator gen = at::detail::getDefaultCPUGenerator();  // a handle on the global generator
    gen.set_state(g);
  }
}

void Loop::write_start_files(bool replace) {
  const auto missing = [&](const fs::path& p) { return replace || !fs::exists(p); };
  config_.save(run_.config().string());
  fs::create_directories(run_.images());
  if (missing(run_.root() / "dataset.yaml")) {
    reward::DatasetInfo info;
    info.num_ratings = num_classes_;
    info.rating_labels = teacher::resolve_labels(config_);
    info.task_description = config_.get_string("task_description");
    reward::write_dataset_info(run_.root().string(), info);
  }
  if (missing(run_.metrics())) write_file_atomic(run_.metrics().string(), metrics_header());
  if (learned() && missing(run_.sessions())) write_file_atomic(run_.sessions().string(), sessions_header());
  if (missing(run_.ratings())) write_file_atomic(run_.ratings().string(), "");
  if (preferences() && missing(run_.preferences())) write_file_atomic(run_.preferences().string(), "");
  if (!missing(run_.run_info())) return;
  const int64_t frame_bytes = store_frames_ ? 3 * image_size_ * image_size_ : 0;
  json run{{"task", config_.get_string("task")},
           {"init", config_.get_string("init")},
           {"camera", config_.get_string("camera").empty() ? config_.get_string("task") + "-v2" : config_.get_string("camera")},
           {"method", config_.get_string("method")},
           {"seed", seed_},
           {"task_description", config_.get_string("task_description")},
           {"rating_labels", teacher::resolve_labels(config_)},
           {"image_size", image_size_},
           {"state_dim", state_dim_},
           {"replay_capacity", capacity_},
           {"bytes_per_step",
            {{"replay", buffer_->bytes() / capacity_},
             {"frame", frame_bytes},
             {"frame_kept_as", !store_frames_ ? "re-rendered from sim_state" : packed_frames_ ? "zstd against the first frame" : "raw"},
             {"sim_state", state_dim_ * 8},
             {"step_info", 8 + 8 + 8 + 1 + 8}}}};
  write_file_atomic((run_.run_info()).string(), run.dump(2) + "\n");
}

void Loop::check_resume_config() {
  Config saved = load_run_config(run_.root().string());
  for (const auto& k : config_.schema().keys()) {
    if (resume_may_change(k.key)) continue;
    std::string a = value_text(saved, k), b = value_text(config_, k);
    if (a != b)
      throw Error("cannot resume " + run_.root().string() + ": it was made with " + k.key + "=" + a + ", this asks " + k.key +
                  "=" + b + " (only schedule length, query budget, evaluation, threads, the reward inference's precision and teacher "
                  "connection settings may change)");
  }
}

TrainResult Loop::run() {
  if (options_.resume && run_.has_checkpoint()) {
    check_resume_config();
    load_checkpoint(run_.latest_checkpoint());
    // Rows and ratings written after the checkpoint are produced again (the same, from the
    // restored streams and the answer store); keep the files consistent with the checkpoint.
    truncate_lines(run_.metrics(), metric_rows_ + 1, {});
    upgrade_csv_header(run_.metrics(), metrics_header());
    truncate_lines(preferences() ? run_.preferences() : run_.ratings(), static_cast<int64_t>(rated_labels_.size()),
                   run_.after_checkpoint());
    if (learned()) truncate_lines(run_.sessions(), session_rows_ + 1, {});
    // The config may differ in a key a resume may change (e.g. num_train_steps): record the new one.
    write_start_files(false);
  } else {
    // A new run, or one stopped before its first checkpoint: nothing of it counts yet, so it
    // starts again with the config given (a resume may correct a value that never ran).
    if (options_.resume) {
      truncate_lines(preferences() ? run_.preferences() : run_.ratings(), 0, run_.after_checkpoint());
      std::error_code ec;
      fs::remove_all(run_.checkpoints() / ".tmp", ec);
    }
    write_start_files(true);
  }
  if (options_.resume && vlm_teacher_) vlm_teacher_->restore_budget_used(budget_used_);
  // Config-derived settings again (a resume may have changed num_train_steps).
  const int64_t total = config_.get_int("num_train_steps");
  const int64_t seed_steps = config_.get_int("num_seed_steps");
  const int64_t first_feedback = seed_steps + config_.get_int("num_unsup_steps");
  const int64_t K = config_.get_int("num_interact");
  const int64_t eval_freq = config_.get_int("eval_frequency");
  const int64_t save_interval = config_.get_int("save_interval");
  const int64_t max_feedback = config_.get_int("max_feedback");
  const int64_t knn_k = config_.get_int("knn_k");
  if (next_save_ == 0) next_save_ = save_interval;

  const int64_t obs_dim = static_cast<int64_t>(env_->observation_space().size());
  const int64_t act_dim = static_cast<int64_t>(env_->action_space().size());
  std::vector<float> obs(obs_dim), next_obs(obs_dim), act(act_dim);
  std::vector<double> act_d(act_dim);
  const size_t frame_bytes = static_cast<size_t>(3 * image_size_ * image_size_);
  std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
  const double goal = config_.get_double("progress_goal");

  start_ = std::chrono::steady_clock::now();
  start_step_ = step_;
  Progress progress("train", total, options_.show_progress && config_.get_bool("progress"), step_);
  double last_success = last_evaluated_success();  // a resumed run that is already done evaluates nothing
  bool episode_open = false;
  double ep_learned = 0, ep_true = 0, p_start = NAN;
  bool ep_success = false;

  auto start_episode = [&] {
    const auto& o = env_->reset(seed_ * kEpisodeSeedStride + static_cast<uint64_t>(episode_));
    std::copy(o.begin(), o.end(), obs.begin());
    ep_learned = ep_true = 0;
    ep_success = false;
    p_start = NAN;
    episode_open = true;
  };

  while (step_ < total) {
    if (options_.stop_after_step > 0 && step_ >= options_.stop_after_step) {
      progress.finish("stopped");
      TrainResult r;
      r.steps = step_;
      return r;
    }
    if (!episode_open) start_episode();

    if (step_ < seed_steps) {
      for (auto& a : act) a = uniform(action_rng_);
    } else {
      agent_->act(obs.data(), act.data(), true);
    }

    // A rating session's fit changes the reward model: the steps before it get their rewards
    // from the model they were taken under.
    const bool feedback_now = step_ == first_feedback || (step_ > first_feedback && learned() &&
                                                          (step_ - first_feedback) % K == 0 && queries_spent_ < max_feedback);
    if (feedback_now && learned()) ep_learned += reward_pending_steps();
    // Before an episode ends, a short run may hold no rewarded step for SAC to sample yet.
    if (step_ > seed_steps && learned() && buffer_->pending() == buffer_->size()) ep_learned += reward_pending_steps();
    if (step_ == first_feedback) {
      feedback_round();
      reset_critic();
    } else if (step_ > first_feedback) {
      if (feedback_now) {
        feedback_round();
        // Not in the paper: a critic fitted to the previous reward model's labels can keep
        // values the relabelled buffer no longer supports (docs/TRAIN.md, sweep-into-quick).
        if (config_.get_bool("reset_critic_each_session")) reset_critic();
      }
      sac_row_.add(agent_->update(*buffer_, step_));
    } else if (step_ > seed_steps) {
      sac_row_.add(agent_->update_state_entropy(*buffer_, step_, knn_k));
    }

    std::copy(act.begin(), act.end(), act_d.begin());
    const auto& sr = env_->step(act_d);
    const bool done = sr.truncated || sr.terminated;
    std::copy(sr.observation.begin(), sr.observation.end(), next_obs.begin());
    const int64_t slot = buffer_->next_slot();
    if (std::isnan(p_start)) p_start = sr.info.progress;
    const double p = goal != p_start ? std::clamp((sr.info.progress - p_start) / (goal - p_start), 0.0, 1.0) : 0.0;
    if (learned()) {
      uint8_t* frame = next_pending_frame();
      image_to_chw(env_->render(), image_size_, frame);
      keep_frame(slot, frame);
      auto s = env_->state();
      std::copy(s.begin(), s.end(), store_.states.data_ptr<double>() + slot * state_dim_);
    }
    store_.episode.data_ptr<int64_t>()[slot] = episode_;
    store_.ep_step.data_ptr<int64_t>()[slot] = env_->elapsed_steps() - 1;
    store_.progress.data_ptr<double>()[slot] = p;
    store_.success.data_ptr<uint8_t>()[slot] = sr.info.success;
    store_.true_reward.data_ptr<double>()[slot] = sr.reward;
    if (learned()) {
      buffer_->add_pending(obs.data(), act.data(), next_obs.data(), done, sr.terminated);
      if (done || buffer_->pending() == step_reward_batch_) ep_learned += reward_pending_steps();
    } else {
      buffer_->add(obs.data(), act.data(), static_cast<float>(sr.reward), next_obs.data(), done, sr.terminated);
      ep_learned += static_cast<float>(sr.reward);
    }
    ep_true += sr.reward;
    ep_success = ep_success || sr.info.success;
    obs.swap(next_obs);
    ++step_;

    if (done) {
      episode_open = false;
      ++episode_;
      ++row_episodes_;
      row_successes_ += ep_success;
      row_learned_ += ep_learned;
      row_true_ += ep_true;
    }
    if (step_ % eval_freq == 0 || step_ == total) {
      EvalResult ev;
      timed(phase_s_.eval, [&] { ev = evaluate(static_cast<int>(config_.get_int("num_eval_episodes")), "", false,
                                           config_.get_bool("eval_learned_return"));
      });
      last_success = ev.success_rate;
      write_metrics_row(ev);
    }
    // Checkpoints only at episode ends: the env needs no saving (the next episode's reset seed
    // follows from the episode counter).
    if (!episode_open && (step_ >= next_save_ || step_ == total)) {
      while (next_save_ <= step_) next_save_ += save_interval;
      save_checkpoint();
    }
    if (step_ % 100 == 0 || step_ == total) {
      char status[160];
      std::snprintf(status, sizeof status, "success %s  queries %lld/%lld  ratings %zu",
                    std::isnan(last_success) ? "-" : std::to_string(last_success).substr(0, 4).c_str(),
                    static_cast<long long>(queries_spent_), static_cast<long long>(max_feedback), rated_labels_.size());
      progress.update(step_, status + answer_counts_text());
    }
  }
  if (learned()) ep_learned += reward_pending_steps();
  if (episode_open) save_checkpoint();  // a run whose length is not a whole number of episodes
  progress.finish();
  write_expert_curve(run_.expert_reward());
  TrainResult res;
  res.steps = step_;
  res.final_success = last_success;
  res.queries_spent = queries_spent_;
  res.ratings = static_cast<int64_t>(rated_labels_.size());
  res.wall_s = wall_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  return res;
}

void Loop::load_for_eval() {
  if (!run_.has_checkpoint()) throw Error(run_.root().string() + " has no checkpoint (checkpoints/latest) yet");
  load_checkpoint(run_.latest_checkpoint());
}

}  // namespace

Config load_run_config(const std::string& run_dir) {
  fs::path p = fs::path(run_dir) / "config.yaml";
  if (!fs::exists(p)) throw Error(run_dir + " holds no run (no config.yaml)");
  return resolve_train_config({p.string()}, {});
}

TrainResult run_training(const Config& config, const TrainOptions& options) {
  if (options.run_dir.empty()) throw Error("no run directory given");
  // Taken and locked before anything is built (a VLM teacher creates its answer store in it); a
  // new run's folder that building the loop left without a file is removed again.
  RunDir run = options.resume ? RunDir::resume(options.run_dir) : RunDir::create(options.run_dir);
  Loop loop(config, options, std::move(run));
  return loop.run();
}

EvalResult evaluate_run(const std::string& run_dir, const EvalOptions& options) {
  Config c = load_run_config(run_dir);
  // A run made with bf16 inference on another CPU evaluates here in fp32 where this one lacks
  // AVX512-BF16: only the learned return depends on it (rewards within 3e-3 of bf16's).
  const std::string made_with = c.get_string("reward_infer_precision");
  if (made_with == "bf16" && !cpu_has_native_bf16()) c.set("reward_infer_precision", "fp32", "erlvlm eval");
  TrainOptions o;
  o.run_dir = run_dir;
  o.resume = true;  // the run's own buffer size
  Loop loop(c, o, RunDir::unlocked(run_dir));
  loop.load_for_eval();
  auto r = loop.evaluate(options.episodes, options.record_dir, options.show_progress);
  r.reward_precision = c.get_string("reward_infer_precision");
  r.run_reward_precision = made_with;
  loop.write_expert_curve(RunDir::unlocked(run_dir).expert_reward());
  return r;
}

}  // namespace erlvlm::train

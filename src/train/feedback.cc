#include "feedback.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/reward/config.h"
#include "erlvlm/reward/trainer.h"

namespace erlvlm::train {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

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

}  // namespace

std::vector<int64_t> sample_segment_ends(const StepStore& store, int64_t stored_steps, int64_t finished_episodes,
                                         const QueryPool& pool, int64_t count, std::mt19937_64& rng) {
  const int64_t cap = store.capacity();
  const auto whole_segment = [&](int64_t s) { return store.info(s).episode_step >= pool.segment - 1; };
  const auto in_pool = [&](int64_t s) {
    const int64_t e = store.info(s).episode;
    if (e >= finished_episodes || e < finished_episodes - pool.pool_episodes || !whole_segment(s)) return false;
    // An episode's last step: the next slot holds another episode or nothing yet.
    const int64_t next = (s + 1) % cap;
    return (s + 1 < stored_steps || stored_steps == cap) && store.info(next).episode == e;
  };
  int64_t pooled = 0, whole = 0;
  for (int64_t s = 0; s < stored_steps; ++s) {
    whole += whole_segment(s);
    if (pool.pool_episodes > 0) pooled += in_pool(s);
  }
  if (whole == 0) throw Error("no stored segment of " + std::to_string(pool.segment) + " steps to rate yet");
  const std::function<bool(int64_t)> valid = pooled > 0 ? std::function<bool(int64_t)>(in_pool) : whole_segment;
  std::uniform_int_distribution<int64_t> pick(0, stored_steps - 1);
  std::vector<int64_t> ends;
  while (static_cast<int64_t>(ends.size()) < count) {
    const int64_t s = pick(rng);
    if (valid(s)) ends.push_back(s);
  }
  return ends;
}

Feedback::Feedback(const Config& config, const LoopSettings& settings, const RunDir& run, StepStore& store,
                   reward::RewardEnsemble& ensemble)
    : config_(config), settings_(settings), run_(run), store_(store), ensemble_(ensemble) {
  sample_rng_.seed(derive_seed(settings_.seed, Stream::SegmentSampling));
  class_counts_.assign(settings_.preferences() ? 3 : settings_.num_ratings, 0);
  const int64_t budget = std::max<int64_t>(1, settings_.schedule.max_feedback);
  const int64_t S = settings_.image_size;
  frames_ = torch::zeros({budget, settings_.segment, 3, S, S}, torch::kUInt8);
  if (settings_.preferences()) second_frames_ = torch::zeros_like(frames_);

  Config tc = config_;
  tc.set("teacher.cache_dir", run_.answers().string(), "run directory");
  if (tc.get_string("teacher.kind") != "synthetic") vlm_teacher_ = teacher::make_teacher(tc);
  Config gt = config_;
  gt.set("teacher.kind", "synthetic", "ground truth");
  gt.set("teacher.label_from", "progress", "ground truth");
  gt.set("teacher.accuracy", "1.0", "ground truth");
  gt.set("teacher.confusion", "[]", "ground truth");
  gt.set("teacher.noise", "0", "ground truth");
  gt.set("teacher.latency_s", "0", "ground truth");
  truth_ = teacher::make_teacher(gt);
  if (config_.get_string("teacher_render_quality") == "full" && config_.get_string("render_quality") != "full") {
    Config full = config_;
    full.set("render_quality", "full", "teacher_render_quality=full");
    teacher_env_ = env::make_env(full);
  }
}

fs::path Feedback::answers_file() const { return settings_.preferences() ? run_.preferences() : run_.ratings(); }

teacher::Teacher& Feedback::teacher_for_session(std::unique_ptr<teacher::Teacher>& synthetic) {
  if (vlm_teacher_) return *vlm_teacher_;
  Config tc = config_;
  // The image-dependent noise keeps a frame's lasting misjudgement across sessions, as a VLM
  // does (only its varying share is drawn again); the per-query coin flips need a new stream.
  if (config_.get_double("teacher.noise") > 0)
    tc.set("teacher.trial", std::to_string(sessions_), "session");
  else
    tc.set("teacher.seed", std::to_string(session_teacher_seed(settings_.teacher_seed, sessions_)), "session");
  synthetic = teacher::make_teacher(tc);
  return *synthetic;
}

std::vector<int64_t> Feedback::segment_slots(int64_t end) const {
  std::vector<int64_t> slots;
  const int64_t cap = store_.capacity();
  for (int64_t h = settings_.segment - 1; h >= 0; --h) slots.push_back((end - h + cap) % cap);
  return slots;
}

teacher::Segment Feedback::segment_at(int64_t end) {
  teacher::Segment seg;
  double ret = 0;
  for (const int64_t slot : segment_slots(end)) {
    const StepInfo info = store_.info(slot);
    seg.frames.push_back(teacher_env_ ? store_.rendered_image(slot, *teacher_env_) : store_.image(slot));
    seg.progress.push_back(info.progress);
    seg.success.push_back(info.success);
    ret += info.true_reward;
  }
  seg.env_return = ret;
  return seg;
}

template <typename Answer>
bool Feedback::count_answer(const Answer& a) {
  ++queries_spent_;
  if (a.counted_against_budget) ++budget_used_;
  if (a.ok()) return true;
  ++queries_failed_;
  ++failures_[teacher::failure_name(a.failure)];
  return false;
}

json Feedback::keep_segment(const teacher::Segment& seg, const torch::Tensor& own, int64_t row, const std::string& tag,
                           torch::Tensor& dest) {
  json paths = json::array();
  for (int64_t h = 0; h < settings_.segment; ++h) {
    char name[64];
    std::snprintf(name, sizeof name, "images/%06lld_%s%02lld.png", static_cast<long long>(row), tag.c_str(),
                  static_cast<long long>(h));
    save_png((run_.root() / name).string(), seg.frames[h]);
    paths.push_back(name);
  }
  dest[row].copy_(own);
  return paths;
}

torch::Tensor Feedback::own_frames(const std::vector<int64_t>& ends) const {
  const int64_t H = settings_.segment, S = settings_.image_size, frame_bytes = store_.frame_bytes();
  auto out = torch::empty({static_cast<int64_t>(ends.size()), H, 3, S, S}, torch::kUInt8);
  uint8_t* p = out.data_ptr<uint8_t>();
  for (const int64_t end : ends)
    for (const int64_t slot : segment_slots(end)) store_.frame(slot, p), p += frame_bytes;
  return out;
}

std::unique_ptr<Feedback::Asked> Feedback::ask(int64_t step, int64_t stored_steps, int64_t finished_episodes) {
  const int64_t queries = settings_.schedule.queries_to_ask(queries_spent_);
  if (queries <= 0) return nullptr;
  const QueryPool pool{settings_.segment, settings_.query_pool_episodes};
  const bool pairs = settings_.preferences();
  const auto ends = sample_segment_ends(store_, stored_steps, finished_episodes, pool, pairs ? 2 * queries : queries,
                                        sample_rng_);
  auto a = std::make_unique<Asked>();
  a->step = step;
  // Pairs are (ends[2i], ends[2i + 1]).
  std::vector<int64_t> first_ends, second_ends;
  for (size_t i = 0; i < ends.size(); ++i) (pairs && i % 2 ? second_ends : first_ends).push_back(ends[i]);
  for (auto e : first_ends) a->first.push_back(segment_at(e));
  for (auto e : second_ends) a->second.push_back(segment_at(e));
  a->own_first = own_frames(first_ends);
  if (pairs) a->own_second = own_frames(second_ends);
  a->teacher = &teacher_for_session(a->synthetic);
  a->asked_at = std::chrono::steady_clock::now();
  return a;
}

void Feedback::answer(Asked& a, bool preferences) {
  if (preferences)
    a.preferences = a.teacher->compare(a.first, a.second);
  else
    a.ratings = a.teacher->rate(a.first);
  a.answer_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - a.asked_at).count();
}

void Feedback::keep(Asked& a) {
  if (settings_.preferences())
    keep_preferences(a);
  else
    keep_ratings(a);
  ++sessions_;
}

void Feedback::run_session(int64_t step, int64_t stored_steps, int64_t finished_episodes) {
  auto a = ask(step, stored_steps, finished_episodes);
  if (!a) return;
  answer(*a, settings_.preferences());
  keep(*a);
}

bool Feedback::start_session(int64_t step, int64_t stored_steps, int64_t finished_episodes) {
  if (asked_) throw Error("internal: a feedback session is already in flight");
  asked_ = ask(step, stored_steps, finished_episodes);
  if (!asked_) return false;
  Asked* a = asked_.get();
  const bool preferences = settings_.preferences();
  answering_ = std::async(std::launch::async, [a, preferences] { answer(*a, preferences); });
  return true;
}

bool Feedback::session_answered() const {
  return asked_ && answering_.wait_for(std::chrono::seconds(0)) == std::future_status::ready;
}

double Feedback::finish_session() {
  if (!asked_) throw Error("internal: no feedback session in flight");
  const std::unique_ptr<Asked> a = std::move(asked_);
  answering_.get();
  keep(*a);
  return a->answer_s;
}

Feedback::~Feedback() {
  if (answering_.valid()) answering_.wait();
}

template <typename Answer, typename Describe>
void Feedback::keep_answers(const std::vector<Answer>& answers, int64_t step, const fs::path& file, Describe&& describe) {
  std::string lines;
  for (size_t i = 0; i < answers.size(); ++i) {
    if (!count_answer(answers[i])) continue;
    json j;
    const int64_t label = describe(i, static_cast<int64_t>(labels_.size()), j);
    j["step"] = step;
    lines += j.dump() + "\n";
    labels_.push_back(label);
    ++class_counts_[label < 0 ? class_counts_.size() - 1 : static_cast<size_t>(label)];
  }
  // Persisted before any fit: a crash after this point loses no answer.
  append_text(file, lines);
  check_usable_answers(answers, step);
}

void Feedback::keep_ratings(Asked& a) {
  const auto truths = truth_->rate(a.first);
  const auto& answers = a.ratings;
  keep_answers(answers, a.step, run_.ratings(), [&](size_t i, int64_t row, json& j) {
    const int rating = *answers[i].rating;
    j["frames"] = keep_segment(a.first[i], a.own_first[i], row, "", frames_);
    j["rating"] = rating;
    j["teacher"] = a.teacher->name();
    if (!answers[i].analysis().empty()) j["text"] = answers[i].analysis();
    j["progress"] = a.first[i].progress.back();
    if (truths[i].ok()) {
      j["true_rating"] = *truths[i].rating;
      ++truth_total_;
      truth_correct_ += *truths[i].rating == rating;
    }
    return static_cast<int64_t>(rating);
  });
}

void Feedback::keep_preferences(Asked& a) {
  // Ground truth: the higher final progress (success first), as the synthetic teacher.
  const auto score = [](const teacher::Segment& s) { return s.success.back() ? 2.0 : s.progress.back(); };
  const auto& answers = a.preferences;
  keep_answers(answers, a.step, run_.preferences(), [&](size_t i, int64_t row, json& j) {
    const int preference = *answers[i].preference;
    j["frames_a"] = keep_segment(a.first[i], a.own_first[i], row, "a", frames_);
    j["frames_b"] = keep_segment(a.second[i], a.own_second[i], row, "b", second_frames_);
    j["preference"] = preference;
    j["teacher"] = a.teacher->name();
    const double sa = score(a.first[i]), sb = score(a.second[i]);
    const int truth = sa == sb ? -1 : (sa > sb ? 0 : 1);
    j["true_preference"] = truth;
    if (truth >= 0 && preference >= 0) {
      ++truth_total_;
      truth_correct_ += truth == preference;
    }
    return static_cast<int64_t>(preference);
  });
}

template <typename Answer>
void Feedback::check_usable_answers(const std::vector<Answer>& answers, int64_t step) {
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
  const std::string what = "the feedback session at step " + std::to_string(step) + " got no usable answer (" +
                           std::to_string(answers.size()) + " queries failed: " + kinds + ")";
  const int64_t limit = settings_.max_empty_sessions;
  if (limit > 0 && empty_sessions_ >= limit)
    throw Error(what + ", the " + std::to_string(empty_sessions_) + "th in a row: stopping (max_empty_sessions=" +
                std::to_string(limit) + "); fix the teacher, then resume with --resume " + run_.root().string());
  std::fprintf(stderr, "\nerlvlm: warning: %s; the reward learns nothing from it\n", what.c_str());
}

int64_t Feedback::fit() {
  const int64_t m = answers();
  if (m == 0) return 0;
  reward::FitSettings fit_settings = reward::fit_settings_from(config_);
  fit_settings.seed = session_fit_seed(settings_.seed, sessions_);
  reward::RewardTrainer trainer(ensemble_, fit_settings);
  optimizer_from_bytes(trainer.optimizer(), reward_opt_);
  int64_t passes = 0;
  if (settings_.preferences()) {
    int usable = 0;
    for (auto p : labels_) usable += p >= 0;
    if (usable > 0) {
      auto summary = trainer.fit_preferences(frames_.slice(0, 0, m), second_frames_.slice(0, 0, m), labels_);
      reward_acc_ = summary.last().accuracy;
      fit_passes_ = passes = static_cast<int64_t>(summary.passes.size());
    }
  } else {
    reward::RatedSegments data;
    data.frames = frames_.slice(0, 0, m);
    data.labels = labels_;
    data.num_classes = settings_.num_ratings;
    auto summary = trainer.fit(data);
    reward_acc_ = summary.last().accuracy;
    fit_passes_ = passes = static_cast<int64_t>(summary.passes.size());
  }
  reward_opt_ = optimizer_bytes(trainer.optimizer());
  return passes;
}

std::optional<std::pair<double, double>> rated_span_of(const torch::Tensor& segment_rewards,
                                                       const std::vector<int64_t>& labels) {
  if (labels.empty()) return std::nullopt;
  const auto [lowest, highest] = std::minmax_element(labels.begin(), labels.end());
  if (*lowest == *highest) return std::nullopt;
  auto l = torch::tensor(labels, torch::kInt64);
  auto r = segment_rewards.to(torch::kFloat64);
  auto class_mean = [&](int64_t c) { return r.index({l == c}).mean().item<double>(); };
  return std::make_pair(class_mean(*lowest), class_mean(*highest));
}

std::optional<std::pair<double, double>> Feedback::rated_reward_span() {
  const int64_t m = answers();
  if (settings_.preferences() || m == 0) return std::nullopt;
  // A segment's reward is its frames' mean (the rating objective sums them: the same order).
  auto per_frame = ensemble_.mean_rewards(frames_.slice(0, 0, m).flatten(0, 1), settings_.reward_infer_batch);
  return rated_span_of(per_frame.view({m, settings_.segment}).mean(1), labels_);
}

double Feedback::teacher_accuracy() const {
  return truth_total_ ? static_cast<double>(truth_correct_) / static_cast<double>(truth_total_) : NAN;
}

std::vector<std::string> Feedback::class_names() const {
  if (settings_.preferences()) return {"pref_first", "pref_second", "pref_unsure"};
  std::vector<std::string> names;
  for (size_t k = 0; k < class_counts_.size(); ++k) names.push_back("rated_" + std::to_string(k));
  return names;
}

std::string Feedback::class_counts_text() const {
  int64_t total = 0;
  std::string counts;
  for (size_t c = 0; c < class_counts_.size(); ++c) {
    total += class_counts_[c];
    counts += (c ? "/" : "") + std::to_string(class_counts_[c]);
  }
  return total > 0 ? " (" + counts + ")" : "";
}

std::vector<StateField> Feedback::checkpoint_fields() {
  return {
      plain_field("sessions", sessions_),
      plain_field("queries_spent", queries_spent_),
      plain_field("queries_failed", queries_failed_),
      plain_field("budget_used", budget_used_),
      plain_field("truth_total", truth_total_),
      plain_field("truth_correct", truth_correct_),
      plain_field("class_counts", class_counts_),
      plain_field("failures", failures_),
      plain_field("labels", labels_),
      maybe_nan_field("reward_acc", reward_acc_),
      plain_field("fit_passes", fit_passes_, kOptionalField),
      rng_field("sample_rng", sample_rng_),
  };
}

void Feedback::save(torch::serialize::OutputArchive& archive, const fs::path& dir) {
  const int64_t rows = std::max<int64_t>(answers(), 1);
  archive.write("rated_frames", frames_.slice(0, 0, rows).clone());
  if (settings_.preferences()) archive.write("pref_b_frames", second_frames_.slice(0, 0, rows).clone());
  ensemble_.save((dir / "reward").string());
  write_file_atomic((dir / "reward_opt.bin").string(), reward_opt_);
}

void Feedback::load(torch::serialize::InputArchive& archive, const fs::path& dir) {
  const int64_t m = answers();
  // A resume may raise max_feedback (the dataset is allocated at the new budget), or lower it
  // to no fewer answers than the dataset already holds.
  if (m > frames_.size(0))
    throw Error("cannot resume " + run_.root().string() + ": its dataset holds " + std::to_string(m) +
                " answers, more than max_feedback=" + std::to_string(settings_.schedule.max_feedback));
  torch::Tensor f;
  archive.read("rated_frames", f);
  if (m > 0) frames_.slice(0, 0, m).copy_(f.slice(0, 0, m));
  if (settings_.preferences()) {
    archive.read("pref_b_frames", f);
    if (m > 0) second_frames_.slice(0, 0, m).copy_(f.slice(0, 0, m));
  }
  const bool bf16 = ensemble_.inference_bf16();
  ensemble_ = reward::RewardEnsemble::load((dir / "reward").string());
  ensemble_.set_inference_bf16(bf16);
  reward_opt_ = read_file((dir / "reward_opt.bin").string());
}

void Feedback::restore_budget_used() {
  if (vlm_teacher_) vlm_teacher_->restore_budget_used(budget_used_);
}

}  // namespace erlvlm::train

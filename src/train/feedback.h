#pragma once
// The teacher's side of Algorithm 1: which stored segments a session asks about (the query
// pool), one session of ratings (or RL-VLM-F's preferences), the dataset of every usable answer
// (on disk, ratings.jsonl / preferences.jsonl + images/, before any fit uses it; in memory for
// the fits), and the reward fit on the whole dataset.
#include <torch/torch.h>

#include <chrono>
#include <future>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "erlvlm/train/checkpoint_state.h"
#include "erlvlm/core/config.h"
#include "erlvlm/reward/ensemble.h"
#include "erlvlm/teacher/teacher.h"
#include "erlvlm/train/run_dir.h"
#include "settings.h"
#include "step_store.h"

namespace erlvlm::train {

// Where a session's segments come from: the last `pool_episodes` finished episodes (0: every
// stored step), never the episode in progress nor an episode's last step, as the authors'
// code samples them. A segment is `segment` consecutive steps of one episode; the slot of its
// last step is returned, `count` of them drawn uniformly with replacement. Before any episode
// has finished (a run shorter than one), every stored segment is a candidate.
struct QueryPool {
  int64_t segment = 1;
  int64_t pool_episodes = 0;
};
std::vector<int64_t> sample_segment_ends(const StepStore& store, int64_t stored_steps, int64_t finished_episodes,
                                         const QueryPool& pool, int64_t count, std::mt19937_64& rng);

// The mean of `segment_rewards` [n] over the segments of the lowest label and over those of the
// highest label present; none with fewer than two labels (Feedback::rated_reward_span).
std::optional<std::pair<double, double>> rated_span_of(const torch::Tensor& segment_rewards,
                                                       const std::vector<int64_t>& labels);

class Feedback {
 public:
  // `config` is the run's (the teachers are built from it); the ensemble is the one the fits
  // train and the loop's rewards come from.
  Feedback(const Config& config, const LoopSettings& settings, const RunDir& run, StepStore& store,
           reward::RewardEnsemble& ensemble);

  Feedback(const Feedback&) = delete;
  Feedback& operator=(const Feedback&) = delete;
  ~Feedback();  // waits for a session still being answered in the background

  // One session at `step`: up to reward_batch queries from the query pool (fewer when the budget
  // runs out); every usable answer is written to the run directory, then kept for the fits.
  // After max_empty_sessions sessions in a row without a usable answer it throws Error.
  void run_session(int64_t step, int64_t stored_steps, int64_t finished_episodes);

  // async_feedback: the same session with the teacher's answers got in the background. Its
  // segments are taken now; finish_session keeps the answers as run_session does. One session
  // at a time; false when there was nothing to ask (the budget is spent).
  bool start_session(int64_t step, int64_t stored_steps, int64_t finished_episodes);
  bool session_in_flight() const { return asked_ != nullptr; }
  bool session_answered() const;  // in flight and every answer is in
  int64_t session_asked_step() const { return asked_ ? asked_->step : -1; }
  // Waits for the session in flight (rethrowing the teacher's error), then keeps its answers;
  // the seconds from asking to the last answer.
  double finish_session();
  // Fits the reward on the whole dataset (seeded by the session); the passes it ran (0: nothing
  // to learn from yet).
  int64_t fit();

  // The current model's mean reward over the rated frames of the lowest class and of the highest
  // class present (reward_normalize=rated maps them to 0 and 1); none with fewer than two classes
  // or for preferences.
  std::optional<std::pair<double, double>> rated_reward_span();

  int64_t queries_spent() const { return queries_spent_; }
  int64_t queries_failed() const { return queries_failed_; }
  int64_t answers() const { return static_cast<int64_t>(labels_.size()); }
  int64_t sessions() const { return sessions_; }
  int64_t fit_passes() const { return fit_passes_; }
  double reward_accuracy() const { return reward_acc_; }  // the last fit's (NaN before one)
  double teacher_accuracy() const;                        // against ground truth (NaN: none)
  // Answers per class (preferences: first / second / unsure) and their column names.
  const std::vector<int64_t>& class_counts() const { return class_counts_; }
  std::vector<std::string> class_names() const;
  // " (360/0/0)" for the progress line: ratings all of one class give the reward nothing to tell
  // apart, which the line shows from the first session on. Empty before any answer.
  std::string class_counts_text() const;
  // The dataset's file (ratings.jsonl or preferences.jsonl).
  std::filesystem::path answers_file() const;

  std::vector<StateField> checkpoint_fields();
  void save(torch::serialize::OutputArchive& archive, const std::filesystem::path& dir);
  void load(torch::serialize::InputArchive& archive, const std::filesystem::path& dir);
  // A resumed run's teacher counts the queries already spent against teacher.budget.
  void restore_budget_used();

 private:
  // A session from asking to keeping: the segments as the teacher sees them, the run's own
  // frames of them (taken when asked: the buffer may overwrite their slots before the answers
  // come), and the answers.
  struct Asked {
    int64_t step = 0;
    std::vector<teacher::Segment> first, second;  // second: rl-vlm-f's pairs
    torch::Tensor own_first, own_second;          // [n, H, 3, S, S]
    std::unique_ptr<teacher::Teacher> synthetic;
    teacher::Teacher* teacher = nullptr;
    std::vector<teacher::RatingAnswer> ratings;
    std::vector<teacher::PreferenceAnswer> preferences;
    std::chrono::steady_clock::time_point asked_at;
    double answer_s = 0;
  };
  // Null when nothing is left to ask.
  std::unique_ptr<Asked> ask(int64_t step, int64_t stored_steps, int64_t finished_episodes);
  // The teacher's call: on the loop's thread, or (async_feedback) on a thread of its own.
  static void answer(Asked& a, bool preferences);
  void keep(Asked& a);
  void keep_ratings(Asked& a);
  void keep_preferences(Asked& a);
  // The run's frames of the segments ending at `ends` [n, H, 3, S, S].
  torch::Tensor own_frames(const std::vector<int64_t>& ends) const;
  // The segment ending at `end_slot` as the teacher sees it (teacher_render_quality).
  teacher::Segment segment_at(int64_t end_slot);
  // The VLM teacher, or a synthetic one seeded for this session (kept in `synthetic`).
  teacher::Teacher& teacher_for_session(std::unique_ptr<teacher::Teacher>& synthetic);
  // Counts an answer against the budget; false for a failure (never rated).
  template <typename Answer>
  bool count_answer(const Answer& a);
  // Counts every answer, keeps the usable ones (`describe(i, row, line)` writes answer i's
  // dataset line and returns its label) in memory and, first, in `file`.
  template <typename Answer, typename Describe>
  void keep_answers(const std::vector<Answer>& answers, int64_t step, const std::filesystem::path& file,
                    Describe&& describe);
  template <typename Answer>
  void check_usable_answers(const std::vector<Answer>& answers, int64_t step);
  // Writes the frames the teacher saw as images/<row>_<tag><h>.png, and the run's own frames of
  // the segment (`own`, [H, 3, S, S]) into dest[row] (what the reward net fits); the PNGs' paths.
  nlohmann::json keep_segment(const teacher::Segment& seg, const torch::Tensor& own, int64_t row, const std::string& tag,
                              torch::Tensor& dest);
  std::vector<int64_t> segment_slots(int64_t end_slot) const;

  const Config& config_;
  const LoopSettings& settings_;
  const RunDir& run_;
  StepStore& store_;
  reward::RewardEnsemble& ensemble_;
  std::unique_ptr<teacher::Teacher> vlm_teacher_, truth_;
  std::unique_ptr<env::Env> teacher_env_;  // renders the teacher's frames; null: the store's frames
  std::mt19937_64 sample_rng_;
  // The dataset in memory: [max_feedback, H, 3, S, S] (the second segments of pairs apart).
  torch::Tensor frames_, second_frames_;
  std::vector<int64_t> labels_;
  std::string reward_opt_;  // the reward optimiser's state between fits
  // Counters (checkpointed).
  int64_t sessions_ = 0, queries_spent_ = 0, queries_failed_ = 0, budget_used_ = 0;
  int64_t truth_total_ = 0, truth_correct_ = 0, fit_passes_ = 0;
  int64_t empty_sessions_ = 0;  // in a row without a usable answer; not checkpointed (as before)
  std::vector<int64_t> class_counts_;
  std::map<std::string, int64_t> failures_;
  double reward_acc_ = NAN;
  // The session in flight (async_feedback) and its answering thread.
  std::unique_ptr<Asked> asked_;
  std::future<void> answering_;
};

}  // namespace erlvlm::train

// The train command's settings: every module's keys plus the loop's own (reference names).
#include <algorithm>
#include <set>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/env/env.h"
#include "erlvlm/reward/config.h"
#include "erlvlm/similarity/model_info.h"
#include "erlvlm/teacher/teacher.h"
#include "erlvlm/train/train.h"

namespace erlvlm::train {

ConfigSchema train_config_schema() {
  ConfigSchema s;
  s.merge(env::env_config_schema()).merge(teacher::teacher_config_schema()).merge(reward::reward_config_schema());
  s.add_string("method", "erl-vlm",
               "erl-vlm (MAE + stratified + class weights) | rbrl (CE, uniform batches) | rl-vlm-f "
               "(preferences) | env-reward (the task's reward, no teacher) | none (the no-feedback control: "
               "PEBBLE's unsupervised phase, then SAC on zero reward; no teacher, no reward model) | clip-score "
               "(each frame's CLIP score, clip.model_dir) | roboclip (each episode's RoboCLIP score at its last "
               "step, roboclip.model_dir); explicit reward_loss, batch_stratify, weighting_loss override the "
               "method's choice",
               {"erl-vlm", "rbrl", "rl-vlm-f", "env-reward", "none", "clip-score", "roboclip"})
      .add_string("clip.model_dir", "",
                  "method=clip-score: the CLIP model folder (model.yaml, image_encoder.pt, text_embedding.pt; "
                  "scripts/export_clip.py, docs/SIMILARITY.md)")
      .add_string("roboclip.model_dir", "",
                  "method=roboclip: the video model folder (model.yaml with clip_frames, image_encoder.pt, "
                  "text_embedding.pt; scripts/export_roboclip.py)")
      .add_string("roboclip.demo_video", "",
                  "method=roboclip: score episodes against this demonstration's embedding instead of the "
                  "description's (uint8 T x H x W x 3 saved with torch.save; export_roboclip.py --demo)")
      .add_int("num_train_steps", 1000000, "env steps of the whole run")
      .add_int("num_seed_steps", 1000, "uniformly random actions at the start")
      .add_int("num_unsup_steps", 9000, "PEBBLE unsupervised steps (state-entropy reward) after the seed steps")
      .add_int("num_interact", 5000, "K: env steps between rating sessions")
      .add_int("query_pool_episodes", 100,
               "a session's segments come from the last this many finished episodes (never the "
               "episode in progress nor an episode's last step), as in the authors' code; 0 = every "
               "stored step")
      .add_int("reward_batch", 50, "N: segments (rl-vlm-f: pairs) rated per session")
      .add_int("max_feedback", 10000, "query budget of the run (segments or pairs asked); a resume may raise it")
      .add_int("segment", 1, "H: frames per rated segment (consecutive frames of one episode)")
      .add_int("reset_update", 100, "gradient steps right after the critic reset (first session)")
      .add_bool("reset_critic_each_session", false,
                "also reset the critic (and take reset_update steps) after every later rating session's "
                "fit and relabelling; not in the paper (PEBBLE resets it once)")
      .add_bool("async_feedback", false,
                "ask each session's queries in the background while the agent keeps acting and learning "
                "on the current reward; the fit and relabelling come when the answers are in "
                "(docs/TRAIN.md). Off: a seed reproduces a run exactly")
      .add_int("async_feedback_deadline", 0,
               "with async_feedback: the most env steps a session's answers may lag behind the step "
               "it was asked before the loop waits for them; 0 (or more than num_interact) = until "
               "the next session is due")
      .add_int("max_empty_sessions", 3,
               "stop the run after this many feedback sessions in a row whose every query failed (each one "
               "warns); 0 = never stop")
      .add_int("knn_k", 5, "k of the state-entropy k-NN")
      .add_int("eval_frequency", 10000, "env steps between evaluations (a metrics row each)")
      .add_int("num_eval_episodes", 10, "E: episodes per evaluation (deterministic policy)")
      .add_bool("eval_learned_return", true,
                "evaluation also renders each step and sums the learned reward (eval_return_learned); "
                "false skips those renders (bench_env's BM_Render)")
      .add_int("save_interval", 10000, "checkpoint at the first episode end after every this many steps")
      .add_int("replay_capacity", 0, "replay buffer slots (0 = num_train_steps)")
      .add_string("teacher_render_quality", "same",
                  "the frames the teacher rates: same (the run's render_quality) or full (re-rendered "
                  "from the stored simulator state with the scene's shadows and lighting, as the "
                  "authors' VLM saw them; the reward net keeps the run's frames: docs/TRAIN.md)",
                  {"same", "full"})
      .add_bool("store_frames", true,
                "keep each step's frame (uint8, image_size^2 x 3 bytes); false: keep only the "
                "simulator state and re-render frames for sessions and relabelling")
      .add_bool("compress_frames", false,
                "with store_frames: keep the frames zstd-compressed against the run's first frame "
                "(lossless; ~1-8 KB instead of 150 KB at 224 px); a resumed run re-renders them "
                "from the simulator states")
      .add_double("progress_goal", 0.0,
                  "the env progress value of a finished task; ground-truth progress is rescaled "
                  "to [0, 1] between the episode's start value and this (synthetic teacher, plots)")
      .add_int("sac.hidden", 256, "SAC actor/critic hidden width")
      .add_int("sac.layers", 3, "SAC hidden layers")
      .add_int("sac.batch_size", 512, "SAC batch size")
      .add_double("sac.lr", 3e-4, "SAC learning rate of the actor and the critic")
      .add_double("sac.alpha_lr", 1e-4, "SAC learning rate of the temperature (PEBBLE's and the authors' value)")
      .add_string("sac.gradients", "derived",
                  "how SAC's updates compute their gradients: derived (by hand, fast) or autograd (the "
                  "textbook formulation, rl/sac_autograd.h; the same results to float rounding)",
                  {"derived", "autograd"})
      .add_double("sac.init_temperature", 0.1, "SAC initial temperature")
      .add_string("reward_normalize", "none",
                  "the learned reward's scale (not in the paper; docs/TRAIN.md): none (the model's "
                  "own); buffer (standardised over the replay buffer at each relabelling); rated (the "
                  "model's mean on the rated frames of the lowest class -> 0, of the highest -> 1); "
                  "new steps get the same affine map. true/false: older spellings of buffer/none",
                  {"none", "buffer", "rated", "true", "false"})
      .add_int("reward_infer_batch", 256, "frames per batch when relabelling")
      .add_string("reward_infer_precision", "fp32",
                  "the reward CNN's inference (each step's reward, relabelling, evaluation): fp32; bf16 "
                  "(~2.6x faster, needs a CPU with AVX512-BF16, rewards within ~3e-3; fits stay fp32); or "
                  "auto: bf16 where the CPU has AVX512-BF16, else fp32 (the run records which)",
                  {"fp32", "bf16", "auto"})
      .add_bool("progress", true, "live progress line on stderr")
      .add_string("report_group", "", "the group erlvlm report draws this run in (default: its task and method)");
  return s;
}

std::vector<std::string> map_overrides(const std::vector<std::string>& overrides) {
  std::vector<std::string> out;
  for (const auto& o : overrides) {
    if (o.rfind("teacher=", 0) == 0)
      out.push_back("teacher.kind=" + o.substr(8));
    else
      out.push_back(o);
  }
  return out;
}

namespace {
void check_positive(const Config& c, const std::string& key, int64_t min = 1) {
  if (c.get_int(key) < min)
    throw Error(key + " must be >= " + std::to_string(min) + ", got " + std::to_string(c.get_int(key)));
}
// The similarity methods' model folder, read before the run starts: model.yaml's checks here
// (the TorchScript files load when the loop is built).
void check_similarity_model(const Config& c, const std::string& method) {
  const bool clip = method == "clip-score";
  const std::string key = clip ? "clip.model_dir" : "roboclip.model_dir";
  const std::string& dir = c.get_string(key);
  if (dir.empty())
    throw Error("method=" + method + " needs " + key + "=DIR, a model folder (scripts/" +
                (clip ? "export_clip.py" : "export_roboclip.py") + ", docs/SIMILARITY.md)");
  const auto info = similarity::read_model_info(dir, clip ? similarity::ModelKind::Image : similarity::ModelKind::Video);
  // The embedding is of the text it was exported with: a folder made for another task's
  // description would score every frame against the wrong goal.
  const std::string& description = c.get_string("task_description");
  const bool demo = !clip && !c.get_string("roboclip.demo_video").empty();  // the description is not scored
  if (!info.text.empty() && info.text != description && !demo)
    throw Error(key + "=" + dir + " embeds \"" + info.text + "\", not task_description \"" + description +
                "\": export the folder again with --description, or set task_description");
  const std::string& scale = c.get_string("reward_normalize");
  if (scale == "rated" || (!clip && scale != "none" && scale != "false"))
    throw Error("reward_normalize=" + scale + " with method=" + method + ": " +
                (clip ? "rated maps rating classes to 0 and 1, and clip-score has no ratings (use buffer or none)"
                      : "roboclip's sparse episode reward is never relabelled (use none)"));
}

}  // namespace

Config resolve_train_config(const std::vector<std::string>& yaml_files, const std::vector<std::string>& overrides) {
  Config c = Config::resolve(train_config_schema(), yaml_files, map_overrides(overrides));
  c.set("task", env::canonical_task_name(c.get_string("task")), "task");
  const std::string& method = c.get_string("method");
  const bool similarity = method == "clip-score" || method == "roboclip";
  const bool rated = method != "env-reward" && method != "none" && !similarity;  // a teacher and a reward model
  if (method == "rbrl") {
    if (!c.is_set("reward_loss")) c.set("reward_loss", "ce", "method=rbrl");
    if (!c.is_set("batch_stratify")) c.set("batch_stratify", "false", "method=rbrl");
    if (!c.is_set("weighting_loss")) c.set("weighting_loss", "false", "method=rbrl");
  }
  // RL-VLM-F's preference model is Bradley-Terry with cross-entropy; the MAE default is ERL-VLM's
  // rating loss (with it the tiny drawer-open test's fit stayed at chance, 0.52).
  if (method == "rl-vlm-f" && !c.is_set("reward_loss")) c.set("reward_loss", "ce", "method=rl-vlm-f");
  if (!c.is_set("teacher.seed")) c.set("teacher.seed", std::to_string(c.get_int("seed")), "seed");
  // Resolved here, so that config.yaml records the precision the run used on this CPU.
  if (c.get_string("reward_infer_precision") == "auto")
    c.set("reward_infer_precision", cpu_has_native_bf16() ? "bf16" : "fp32", "reward_infer_precision=auto");
  for (const char* k : {"num_train_steps", "num_interact", "reward_batch", "segment", "eval_frequency",
                        "num_eval_episodes", "save_interval", "reset_update", "sac.hidden", "sac.layers",
                        "sac.batch_size", "knn_k", "reward_infer_batch"})
    check_positive(c, k);
  for (const char* k : {"num_seed_steps", "num_unsup_steps", "max_feedback", "replay_capacity", "max_empty_sessions",
                        "query_pool_episodes", "async_feedback_deadline"})
    check_positive(c, k, 0);
  if (c.get_int("num_seed_steps") + c.get_int("num_unsup_steps") < 1)
    throw Error("num_seed_steps + num_unsup_steps must be >= 1 (the first rating session needs stored steps)");
  if (c.get_int("segment") > c.get_int("max_episode_steps"))
    throw Error("segment (" + std::to_string(c.get_int("segment")) + ") is longer than an episode (max_episode_steps=" +
                std::to_string(c.get_int("max_episode_steps")) + ")");
  if (rated && c.get_string("reward_net") != "cnn")
    throw Error("reward_net=" + c.get_string("reward_net") + ": erlvlm train learns from images (reward_net=cnn)");
  // The prompts embed the description as an instruction ("performing the task {task}. ...",
  // RL-VLM-F's "The goal is to {task}."): a sentence of its own reads "The goal is to The drawer
  // is opened.".
  const std::string& description = c.get_string("task_description");
  if (rated && !description.empty() && description.back() == '.')
    throw Error("task_description \"" + description + "\" is a sentence: the prompts embed it as an instruction "
                "(\"the task {task}\", \"The goal is to {task}\"), e.g. \"open the drawer\"; drop the final period");
  if (rated && c.get_int("image_size") < 47)
    throw Error("image_size must be >= 47 for the reward CNN, got " + std::to_string(c.get_int("image_size")));
  // Batches are drawn with replacement, so a short run's small buffer is fine; past this bound a
  // batch's tensors alone would fill memory.
  constexpr int64_t kMaxSacBatch = 65536;
  if (c.get_int("sac.batch_size") > kMaxSacBatch)
    throw Error("sac.batch_size must be at most " + std::to_string(kMaxSacBatch) + ", got " +
                std::to_string(c.get_int("sac.batch_size")));
  if (c.get_int("replay_capacity") > 0 && c.get_int("replay_capacity") < c.get_int("max_episode_steps"))
    throw Error("replay_capacity (" + std::to_string(c.get_int("replay_capacity")) +
                ") must hold at least one episode (max_episode_steps=" + std::to_string(c.get_int("max_episode_steps")) + ")");
  // PEBBLE's k-NN needs more stored states than k when its first update runs.
  if (c.get_int("num_unsup_steps") > 0 && c.get_int("knn_k") >= c.get_int("num_seed_steps"))
    throw Error("knn_k (" + std::to_string(c.get_int("knn_k")) + ") must be smaller than num_seed_steps (" +
                std::to_string(c.get_int("num_seed_steps")) + "): the state-entropy k-NN starts on the seed steps' states");
  if (method == "rl-vlm-f" && c.get_string("reward_normalize") == "rated")
    throw Error("reward_normalize=rated maps rating classes to 0 and 1: method=rl-vlm-f has preferences, "
                "not classes (use buffer or none)");
  if (similarity) check_similarity_model(c, method);
  reward::compute_threads_from(c);
  teacher::resolve_labels(c);  // labels agree with num_ratings
  // The fit's and the synthetic teacher's settings now, not at the first rating session
  // thousands of steps in (and not after the run directory exists).
  if (rated) {
    reward::fit_settings_from(c);
    reward::net_spec_from(c);
    if (c.get_string("teacher.kind") == "synthetic") teacher::make_teacher(c);
  }
  return c;
}

bool resume_may_change(const std::string& key) {
  static const std::set<std::string> keys = {
      "num_train_steps", "max_feedback", "eval_frequency", "num_eval_episodes", "eval_learned_return", "save_interval", "threads", "progress",
      "reward_infer_batch", "reward_infer_precision", "teacher.concurrency", "teacher.timeout_s", "teacher.connect_timeout_s",
      "teacher.max_retries", "teacher.backoff_base_s", "teacher.backoff_max_s", "teacher.max_retry_wait_s",
      "teacher.requests_per_minute", "teacher.api_key_env", "teacher.ca_cert_file", "teacher.base_url", "max_empty_sessions",
      "async_feedback", "async_feedback_deadline", "teacher.latency_s"};
  return keys.count(key) > 0;
}

}  // namespace erlvlm::train

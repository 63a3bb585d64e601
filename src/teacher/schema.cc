// The teacher's configuration keys and the factory.
#include <set>

#include "erlvlm/core/error.h"
#include "erlvlm/teacher/prompts.h"
#include "internal.h"

namespace erlvlm::teacher {

const char* failure_name(Failure f) {
  switch (f) {
    case Failure::None: return "none";
    case Failure::Transport: return "transport";
    case Failure::Timeout: return "timeout";
    case Failure::RateLimited: return "rate_limited";
    case Failure::ServerError: return "server_error";
    case Failure::BadRequest: return "bad_request";
    case Failure::Auth: return "auth";
    case Failure::Blocked: return "blocked";
    case Failure::Empty: return "empty";
    case Failure::Truncated: return "truncated";
    case Failure::Malformed: return "malformed";
    case Failure::TooLarge: return "too_large";
    case Failure::OutOfScale: return "out_of_scale";
    case Failure::Budget: return "budget";
    case Failure::NoGroundTruth: return "no_ground_truth";
  }
  return "?";
}

const std::string& Answer::analysis() const {
  static const std::string none;
  return stages.empty() ? none : stages[0].text;
}

ConfigSchema teacher_config_schema() {
  PromptSet p = default_prompts();
  ConfigSchema s;
  s.add_int("num_ratings", 3, "number of rating levels n (ratings 0 = worst .. n-1)")
      .add_string_list("rating_labels", {"Bad", "Average", "Good"},
                       "label of each rating level, worst first (default: the paper's set for n)")
      .add_string("task_description", "", "the task the teacher rates against")
      .add_string("teacher.kind", "synthetic", "which teacher", {"synthetic", "gemini", "openai"})
      // HTTP teachers
      .add_string("teacher.base_url", "",
                  "endpoint base URL (default: the public API; a proxy, gateway or local server)")
      .add_string("teacher.model", "", "model for both stages (openai: required)")
      .add_string("teacher.analysis_model", "", "model of the analysis stage (default teacher.model)")
      .add_string("teacher.rating_model", "", "model of the rating stage (default teacher.model)")
      .add_string("teacher.api_key_env", "",
                  "environment variable(s) holding the API key(s), comma-separated; a variable may "
                  "hold several keys separated by commas (default GEMINI_API_KEY / OPENAI_API_KEY)")
      .add_int("teacher.concurrency", 4, "segments queried at the same time")
      .add_int("teacher.max_retries", 4, "retries of a stage after its first attempt")
      .add_double("teacher.backoff_base_s", 1.0, "first backoff wait; doubles each retry")
      .add_double("teacher.backoff_max_s", 60.0, "longest backoff wait")
      .add_double("teacher.max_retry_wait_s", 120.0,
                  "longest server retry hint waited for; a longer one fails the query")
      .add_double("teacher.timeout_s", 120.0,
                  "read timeout: longest silence of the server within one request")
      .add_double("teacher.request_deadline_s", 600.0,
                  "longest time one request may take in all, however the server trickles its answer")
      .add_double("teacher.connect_timeout_s", 10.0, "connect timeout of one request")
      .add_int("teacher.max_response_bytes", 8 << 20,
               "largest response body read; a longer one is cut off and fails as too_large")
      .add_int("teacher.max_answer_bytes", 128 << 10,
               "largest answer text of a stage (the analysis goes into the rating request and the "
               "store); a longer one fails as too_large")
      .add_string("teacher.ca_cert_file", "",
                  "https: PEM file of the CA(s) to trust, e.g. a gateway's (\"\" = the system's)")
      .add_double("teacher.requests_per_minute", 0, "client-side request limit (0 = none)")
      .add_int("teacher.budget", 0, "most queries (segments asked) this teacher sends (0 = no limit)")
      .add_string("teacher.cache_dir", "", "answer store folder (\"\" = no store)")
      .add_bool("teacher.cache_read", true,
                "answer a repeated query from the store (false: ask again, still storing the answer)")
      .add_double("teacher.temperature", 0.0, "sampling temperature")
      .add_int("teacher.max_output_tokens", 1024, "output token cap of each stage")
      .add_int("teacher.seed", 0, "seed (synthetic noise; sent to OpenAI-compatible servers)")
      .add_string("teacher.constrained_output", "auto",
                  "openai: constrained rating output (auto = json_schema, dropped if refused)",
                  {"auto", "json_schema", "guided_choice", "structured_outputs", "none"})
      .add_int("teacher.parse_retries", 1, "re-asks of the rating stage when its answer is off-scale")
      .add_string("teacher.safety_threshold", "BLOCK_NONE", "gemini: threshold of the four filters")
      .add_int("teacher.analysis_thinking_budget", -1,
               "gemini 2.5: thinkingBudget of the analysis stage (-1 = not sent; 2.5 Pro: >= 128)")
      .add_int("teacher.rating_thinking_budget", -1,
               "gemini 2.5: thinkingBudget of the rating stage (-1 = not sent; 0 = off on Flash)")
      .add_string("teacher.analysis_thinking_level", "",
                  "gemini 3: thinkingLevel of the analysis stage (\"\" = not sent; not with a budget)",
                  {"", "minimal", "low", "medium", "high"})
      .add_string("teacher.rating_thinking_level", "",
                  "gemini 3: thinkingLevel of the rating stage (\"\" = not sent; not with a budget)",
                  {"", "minimal", "low", "medium", "high"})
      .add_string("teacher.reasoning_effort", "",
                  "openai: reasoning_effort of both stages, e.g. minimal, low, medium, high "
                  "(\"\" = not sent)")
      .add_string("teacher.max_tokens_field", "auto",
                  "openai: name of the output cap field (auto = max_completion_tokens to "
                  "api.openai.com, max_tokens elsewhere, renamed once if the server refuses it)",
                  {"auto", "max_tokens", "max_completion_tokens"})
      .add_string("teacher.segment_mode", "tile",
                  "multi-frame segments: tile the frames into one image, or rate the last frame",
                  {"tile", "last_frame"})
      .add_int("teacher.tile_columns", 4, "tiles per row in a tiled segment image")
      // prompts
      .add_string("teacher.prompt.system", p.system, "system instruction (\"\" = none)")
      .add_string("teacher.prompt.analysis", p.analysis, "analysis prompt, one image")
      .add_string("teacher.prompt.rating", p.rating, "rating prompt, one image")
      .add_string("teacher.prompt.segment_analysis", p.segment_analysis,
                  "analysis prompt, multi-frame segment")
      .add_string("teacher.prompt.segment_rating", p.segment_rating,
                  "rating prompt, multi-frame segment (one rating per transition)")
      .add_string("teacher.prompt.pair_image_1", p.pair_image_1, "RL-VLM-F: text before image 1")
      .add_string("teacher.prompt.pair_image_2", p.pair_image_2, "RL-VLM-F: text before image 2")
      .add_string("teacher.prompt.pair_analysis", p.pair_analysis,
                  "RL-VLM-F analysis prompt (after the two images)")
      .add_string("teacher.prompt.pair_rating", p.pair_rating, "RL-VLM-F labelling prompt")
      .add_string_list("teacher.label_definitions",
                       {"The task is not completed.",
                        "The task is partially completed, or you believe the transition is "
                        "critical for achieving the goal, such as the target object appear in the "
                        "agent's view, but falls short of completion.",
                        "The task is completed."},
                       "one definition per label, for {label_definitions} (ignored unless there "
                       "is one per label)")
      // synthetic
      .add_string("teacher.label_from", "progress",
                  "synthetic: rate from per-frame progress + success, or from the segment's "
                  "env return in equal-width bins (RbRL)",
                  {"progress", "return"})
      .add_double_list("teacher.thresholds", {},
                       "synthetic: n-2 increasing progress cut points of the classes below the "
                       "top (default i/(n-1)); the top class is success. A list of n-1 (the old "
                       "form) is read as its first n-2")
      .add_double_list("teacher.return_range", {},
                       "synthetic: [min, max] env return for the bins (default: the batch's)")
      .add_double("teacher.noise", 0.0,
                  "synthetic: sd of the image-seeded perception error, in progress units (0 = "
                  "exact; configs/teachers/synthetic_*.yaml hold values calibrated to the paper)")
      .add_double("teacher.success_margin", 0.5,
                  "synthetic: how far past the success line (progress 1) a solved frame is "
                  "perceived; with teacher.noise it sets how often success is missed")
      .add_double("teacher.consistency", 0.5,
                  "synthetic: share of the perception error's variance fixed per image; the rest "
                  "is drawn anew in each rate/compare call (a VLM's run-to-run variation)")
      .add_double("teacher.latency_s", 0.0,
                  "synthetic: seconds each query takes to answer, teacher.concurrency at a time: a "
                  "stand-in for a VLM's response time (a Gemini rating is two requests of 2-5 s), "
                  "to plan async_feedback; the answers are the same")
      .add_int("teacher.trial", 0,
               "synthetic: index of the first rate/compare call (each call advances it); with "
               "teacher.seed it fixes the per-call part of the error")
      .add_double("teacher.accuracy", 1.0,
                  "synthetic, legacy: probability the answer is the true class, else a uniformly "
                  "random other class, drawn per query (not with teacher.noise)")
      .add_double_list("teacher.confusion", {},
                       "synthetic, legacy: n*n row-major P(answer | true class) drawn per query; "
                       "overrides accuracy (not with teacher.noise)");
  return s;
}

std::vector<std::string> default_labels(int n) {
  switch (n) {
    case 2: return {"Bad", "Good"};
    case 3: return {"Bad", "Average", "Good"};
    case 4: return {"Very Bad", "Bad", "Good", "Very Good"};
    case 5: return {"Very Bad", "Bad", "Average", "Good", "Very Good"};
  }
  throw Error("num_ratings=" + std::to_string(n) +
              " has no default labels (2..5); set rating_labels with " + std::to_string(n) +
              " labels");
}

std::vector<std::string> resolve_labels(const Config& config) {
  int n = static_cast<int>(config.get_int("num_ratings"));
  if (n < 2) throw Error("num_ratings must be at least 2, got " + std::to_string(n));
  if (!config.is_set("rating_labels")) return default_labels(n);
  auto labels = config.get_string_list("rating_labels");
  if (static_cast<int>(labels.size()) != n)
    throw Error("rating_labels has " + std::to_string(labels.size()) + " labels but num_ratings is " +
                std::to_string(n));
  std::set<std::string> seen(labels.begin(), labels.end());
  if (seen.size() != labels.size()) throw Error("rating_labels repeats a label");
  return labels;
}

std::unique_ptr<Teacher> make_teacher(const Config& config) {
  const std::string& kind = config.get_string("teacher.kind");
  if (kind == "synthetic") return make_synthetic_teacher(config);
  return make_vlm_teacher(config);
}

}  // namespace erlvlm::teacher

// The HTTP teachers (gemini, openai): the paper's two-stage protocol (appendix C), one query per
// segment or pair of segments:
//   1. analysis: the image(s) and the analysis prompt, answered in free text;
//   2. rating: the rating prompt with that analysis inserted, text only, constrained to the
//      labels where the server takes it, parsed robustly and asked again when off the scale.
// A query answered before comes from the answer store; a new one is counted against the budget
// before it is sent, and a failure is never a rating. How a stage goes over HTTP (retries, keys,
// pacing, fields a server refuses) is the StageClient's (client.cc); keys and entries are the
// store's (store.cc).
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <thread>

#include "erlvlm/core/error.h"
#include "erlvlm/teacher/prompts.h"
#include "erlvlm/teacher/store.h"
#include "erlvlm/teacher/tiling.h"
#include "internal.h"
#include "stage_client.h"

namespace erlvlm::teacher {

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

const char* kAnalysisMarker = "\x01analysis\x01";

// One query before it is asked: the stage-1 parts, the stage-2 prompt with a marker where the
// analysis goes, how to read the answer, and the query's identity in the store.
struct Query {
  std::vector<std::vector<uint8_t>> images;  // PNGs sent, in order
  std::vector<std::string> texts;            // texts sent before each image and after the last
  std::string rating_prompt;                 // with kAnalysisMarker
  wire::Constraint constraint = wire::Constraint::None;
  std::vector<std::string> choices;
  int list_size = 0;
  std::string type;                          // "rating" | "preference"
  std::vector<std::vector<uint8_t>> frames;  // kept in the store (rating queries)
  std::vector<std::string> actions;
  // Reads the rating text into values; returns "" or why it could not.
  std::function<std::string(const std::string&, std::vector<int>&)> parse;
  std::string key, analysis_key;             // in the answer store
};

struct QueryResult {
  Answer answer;
  std::vector<int> values;  // the ratings (one per transition) or the preference
};

class VlmTeacher : public Teacher {
 public:
  explicit VlmTeacher(const Config& c);
  std::string name() const override { return kind_ + ":" + rating_model_; }
  TeacherStats stats() const override;
  void restore_budget_used(int64_t used) override;
  std::vector<RatingAnswer> rate(const std::vector<Segment>& segments) override;
  std::vector<PreferenceAnswer> compare(const std::vector<Segment>& first,
                                        const std::vector<Segment>& second) override;

 private:
  QueryResult run_query(Connection& c, const Query& q);
  QueryResult finish(const Query& q, QueryResult& r, Clock::time_point start, Failure f, std::string error);
  wire::StageRequest stage_request(const std::string& model, int thinking_budget,
                                   const std::string& thinking_level) const;
  wire::StageRequest analysis_request(const Query& q) const;
  wire::StageRequest rating_request(const Query& q, const std::string& analysis) const;
  QueryResult ask(Connection& c, const std::function<Query()>& build);

  // The queries, from segments and templates.
  PromptVars base_vars() const;
  static void add_segment_vars(PromptVars& v, const Segment& s, const std::string& suffix);
  void validate_templates() const;
  std::vector<uint8_t> segment_image(const Segment& s) const;
  Query rating_query(const Segment& s) const;
  Query preference_query(const Segment& a, const Segment& b) const;
  void identify(Query& q) const;

  // The answer store.
  std::optional<QueryResult> from_store(const Query& q);
  std::optional<StageRecord> stored_analysis(const Query& q) const;
  void keep_analysis(const Query& q, const StageRecord& rec) const;
  void save(const Query& q, const QueryResult& r) const;

  void run_parallel(size_t n, const std::function<void(Connection&, size_t)>& job);

  std::string kind_;
  std::string analysis_model_, rating_model_;
  double temperature_ = 0;
  int max_tokens_ = 1024, seed_ = 0;
  int analysis_thinking_ = -1, rating_thinking_ = -1;
  std::string analysis_thinking_level_, rating_thinking_level_, reasoning_effort_;
  int64_t concurrency_ = 1;
  int parse_retries_ = 1;
  bool last_frame_only_ = false;
  int tile_columns_ = 4;
  std::map<std::string, std::string> prompts_;
  std::string label_definitions_;
  json generation_;  // the generation settings asked for, in the store key
  std::unique_ptr<StageClient> client_;
  Budget budget_;
  std::unique_ptr<AnswerStore> store_;
  bool read_store_ = true;  // false: every query is asked again (its answer is still stored)
  mutable std::mutex stats_mutex_;
  TeacherStats stats_;
  std::mutex run_mutex_;
  std::vector<std::unique_ptr<httplib::Client>> connections_;  // one per worker, kept between calls
  uint64_t calls_ = 0;
};

// The protocol, for one query.
QueryResult VlmTeacher::run_query(Connection& c, const Query& q) {
  auto start = Clock::now();
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    ++stats_.queries;
  }
  if (auto hit = from_store(q)) return *hit;
  QueryResult r;
  r.answer.key = q.key;
  if (!budget_.try_take())
    return finish(q, r, start, Failure::Budget,
                  "query budget of " + std::to_string(budget_.limit()) + " spent (teacher.budget)");
  r.answer.counted_against_budget = true;
  if (store_) store_->record_sent(q.key);  // before the request: a kill after it still counts it

  // Stage 1: the analysis, with the image(s). One paid for before is not paid again.
  std::string analysis;
  if (auto kept = stored_analysis(q)) {
    r.answer.stages.push_back(*kept);
    analysis = kept->text;
  } else {
    StageRecord rec{"analysis"};
    wire::StageReply reply = client_->call(c, analysis_request(q), rec);
    r.answer.stages.push_back(rec);
    if (reply.failure != Failure::None) return finish(q, r, start, reply.failure, "analysis: " + reply.error);
    keep_analysis(q, rec);
    analysis = reply.text;
  }

  // Stage 2: the rating over the analysis, text only; an answer off the scale is asked again.
  const wire::StageRequest rating = rating_request(q, analysis);
  std::string why;
  for (int p = 0; p <= parse_retries_; ++p) {
    StageRecord rec{"rating"};
    wire::StageReply reply = client_->call(c, rating, rec);
    r.answer.stages.push_back(rec);
    if (reply.failure != Failure::None) return finish(q, r, start, reply.failure, "rating: " + reply.error);
    why = q.parse(reply.text, r.values);
    if (why.empty()) return finish(q, r, start, Failure::None, "");
  }
  return finish(q, r, start, Failure::OutOfScale, "rating: " + why);
}

// A query's end: its totals, the counts, and the store (an answer) or the failure log.
QueryResult VlmTeacher::finish(const Query& q, QueryResult& r, Clock::time_point start, Failure f,
                               std::string error) {
  Answer& a = r.answer;
  a.failure = f;
  a.error = std::move(error);
  a.latency_s = std::chrono::duration<double>(Clock::now() - start).count();
  for (const auto& s : a.stages) {
    a.input_tokens += s.input_tokens;
    a.output_tokens += s.output_tokens;
    a.reasoning_tokens += s.reasoning_tokens;
  }
  {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    stats_.input_tokens += a.input_tokens;
    stats_.output_tokens += a.output_tokens;
    stats_.reasoning_tokens += a.reasoning_tokens;
    if (f != Failure::None) ++stats_.failures[failure_name(f)];
  }
  if (f != Failure::None && store_) store_->record_failure(q.type, name(), task_, a);
  if (f == Failure::None && store_) save(q, r);
  return r;
}

wire::StageRequest VlmTeacher::stage_request(const std::string& model, int thinking_budget,
                                             const std::string& thinking_level) const {
  wire::StageRequest s;
  s.model = model;
  s.system = prompts_.at("system");
  s.temperature = temperature_;
  s.max_tokens = max_tokens_;
  s.seed = seed_;
  s.thinking_budget = thinking_budget;
  s.thinking_level = thinking_level;
  s.reasoning_effort = reasoning_effort_;
  return s;
}

wire::StageRequest VlmTeacher::analysis_request(const Query& q) const {
  wire::StageRequest s = stage_request(analysis_model_, analysis_thinking_, analysis_thinking_level_);
  for (size_t i = 0; i < q.texts.size(); ++i) {
    if (!q.texts[i].empty()) s.parts.push_back({q.texts[i], nullptr});
    if (i < q.images.size()) s.parts.push_back({"", &q.images[i]});
  }
  return s;
}

wire::StageRequest VlmTeacher::rating_request(const Query& q, const std::string& analysis) const {
  std::string prompt = q.rating_prompt;
  for (size_t at = prompt.find(kAnalysisMarker); at != std::string::npos;
       at = prompt.find(kAnalysisMarker, at + analysis.size()))
    prompt.replace(at, std::strlen(kAnalysisMarker), analysis);
  wire::StageRequest s = stage_request(rating_model_, rating_thinking_, rating_thinking_level_);
  s.parts.push_back({prompt, nullptr});
  s.constraint = q.constraint;
  s.choices = q.choices;
  s.list_size = q.list_size;
  return s;
}

// A query that cannot even be built (a segment without frames, wrong action names) fails as a
// bad request, like one the server refuses.
QueryResult VlmTeacher::ask(Connection& c, const std::function<Query()>& build) {
  try {
    return run_query(c, build());
  } catch (const std::exception& e) {
    QueryResult r;
    r.answer.failure = Failure::BadRequest;
    r.answer.error = e.what();
    return r;
  }
}

std::vector<RatingAnswer> VlmTeacher::rate(const std::vector<Segment>& segments) {
  std::vector<RatingAnswer> out(segments.size());
  run_parallel(segments.size(), [&](Connection& c, size_t i) {
    QueryResult r = ask(c, [&] { return rating_query(segments[i]); });
    auto& a = out[i];
    static_cast<Answer&>(a) = std::move(r.answer);
    if (a.failure != Failure::None) return;
    a.rating = r.values.back();
    a.label = labels_[*a.rating];
    if ((r.values.size() > 1 || segments[i].frames.size() > 1) && !last_frame_only_) a.transition_ratings = r.values;
  });
  return out;
}

std::vector<PreferenceAnswer> VlmTeacher::compare(const std::vector<Segment>& first,
                                                  const std::vector<Segment>& second) {
  if (first.size() != second.size()) throw Error("compare: the two segment lists differ in size");
  std::vector<PreferenceAnswer> out(first.size());
  run_parallel(first.size(), [&](Connection& c, size_t i) {
    QueryResult r = ask(c, [&] { return preference_query(first[i], second[i]); });
    static_cast<Answer&>(out[i]) = std::move(r.answer);
    if (out[i].failure == Failure::None) out[i].preference = r.values[0];
  });
  return out;
}

TeacherStats VlmTeacher::stats() const {
  std::lock_guard<std::mutex> lock(stats_mutex_);
  TeacherStats s = stats_;
  s.requests = client_->requests();
  s.retries = client_->retries();
  s.budget_used = budget_.used();
  return s;
}

// What the store recorded as sent counts too: queries paid after the run's last checkpoint.
void VlmTeacher::restore_budget_used(int64_t used) {
  budget_.set_used(std::max(used, store_ ? store_->sent_count() : int64_t{0}));
}

// --- The queries ---------------------------------------------------------------------------

std::string join(const std::vector<std::string>& items, const std::string& sep) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) out += (i ? sep : "") + items[i];
  return out;
}

PromptVars VlmTeacher::base_vars() const {
  return {{"task", task_}, {"labels", join(labels_, ", ")}, {"label_definitions", label_definitions_},
          {"analysis", kAnalysisMarker}};
}

void VlmTeacher::add_segment_vars(PromptVars& v, const Segment& s, const std::string& suffix) {
  v["n_frames" + suffix] = std::to_string(s.frames.size());
  v["n_transitions" + suffix] = std::to_string(s.frames.empty() ? 0 : s.frames.size() - 1);
  v["actions" + suffix] = s.actions.empty() ? "(not given)" : join(s.actions, ", ");
}

// Renders every template once with dummy values so a bad placeholder fails before any work.
void VlmTeacher::validate_templates() const {
  PromptVars v = base_vars();
  Segment dummy;
  dummy.frames.resize(2);
  add_segment_vars(v, dummy, "");
  add_segment_vars(v, dummy, "_1");
  add_segment_vars(v, dummy, "_2");
  for (const auto& [k, t] : prompts_) render_template(t, v, "teacher.prompt." + k);
}

std::vector<uint8_t> VlmTeacher::segment_image(const Segment& s) const {
  if (s.frames.empty()) throw Error("a segment has no frames");
  if (s.frames.size() == 1 || last_frame_only_) return encode_png(s.frames.back());
  return encode_png(tile_frames(s.frames, tile_columns_));
}

Query VlmTeacher::rating_query(const Segment& s) const {
  Query q;
  q.type = "rating";
  q.choices = labels_;
  bool multi = s.frames.size() > 1 && !last_frame_only_;
  if (multi && !s.actions.empty() && s.actions.size() + 1 != s.frames.size())
    throw Error("a segment of " + std::to_string(s.frames.size()) + " frames needs " +
                std::to_string(s.frames.size() - 1) + " action names, got " + std::to_string(s.actions.size()));
  PromptVars v = base_vars();
  add_segment_vars(v, s, "");
  q.images.push_back(segment_image(s));
  q.texts = {"", render_template(prompts_.at(multi ? "segment_analysis" : "analysis"), v, "teacher.prompt")};
  q.rating_prompt = render_template(prompts_.at(multi ? "segment_rating" : "rating"), v, "teacher.prompt");
  if (multi) {
    for (const auto& f : s.frames) q.frames.push_back(encode_png(f));
    q.actions = s.actions;
  } else {
    q.frames.push_back(q.images[0]);
  }
  const int n = static_cast<int>(s.frames.size()) - 1;
  const auto& labels = labels_;
  if (multi) {
    q.constraint = wire::Constraint::ListOf;
    q.list_size = n;
    q.parse = [labels, n](const std::string& text, std::vector<int>& out) {
      auto p = parse_label_list(text, labels, n);
      out = p.ratings;
      return p.error;
    };
  } else {
    q.constraint = wire::Constraint::OneOf;
    q.parse = [labels](const std::string& text, std::vector<int>& out) {
      auto p = parse_label(text, labels);
      out = p.ratings;
      return p.error;
    };
  }
  identify(q);
  return q;
}

Query VlmTeacher::preference_query(const Segment& a, const Segment& b) const {
  Query q;
  q.type = "preference";
  q.choices = {"0", "1", "-1"};
  q.constraint = wire::Constraint::OneOf;
  PromptVars v = base_vars();
  add_segment_vars(v, a, "_1");
  add_segment_vars(v, b, "_2");
  q.images = {segment_image(a), segment_image(b)};
  q.texts = {render_template(prompts_.at("pair_image_1"), v, "teacher.prompt.pair_image_1"),
             render_template(prompts_.at("pair_image_2"), v, "teacher.prompt.pair_image_2"),
             render_template(prompts_.at("pair_analysis"), v, "teacher.prompt.pair_analysis")};
  q.rating_prompt = render_template(prompts_.at("pair_rating"), v, "teacher.prompt.pair_rating");
  q.parse = [](const std::string& text, std::vector<int>& out) -> std::string {
    auto p = parse_preference(text);
    if (!p) return "answer is not 0, 1 or -1: '" + text.substr(0, 80) + "'";
    out = {*p};
    return "";
  };
  identify(q);
  return q;
}

void VlmTeacher::identify(Query& q) const {
  QueryIdentity id;
  id.teacher = kind_;
  id.analysis_model = analysis_model_;
  id.rating_model = rating_model_;
  id.generation = generation_;
  id.system = prompts_.at("system");
  id.texts = q.texts;
  for (const auto& img : q.images) id.image_hashes.push_back(sha256_hex(img.data(), img.size()));
  id.type = q.type;
  id.rating_prompt = q.rating_prompt;
  id.choices = q.choices;
  id.list_size = q.list_size;
  q.key = query_key(id);
  q.analysis_key = analysis_key(id);
}

// --- The answer store ----------------------------------------------------------------------

std::optional<QueryResult> VlmTeacher::from_store(const Query& q) {
  if (!store_ || !read_store_) return std::nullopt;
  auto e = store_->get_answer(q.key);
  if (!e) return std::nullopt;
  QueryResult r;
  r.answer = std::move(e->answer);
  r.answer.cached = true;
  r.values = std::move(e->values);
  std::lock_guard<std::mutex> lock(stats_mutex_);
  ++stats_.cache_hits;
  return r;
}

std::optional<StageRecord> VlmTeacher::stored_analysis(const Query& q) const {
  if (!store_ || !read_store_) return std::nullopt;
  return store_->get_analysis(q.analysis_key);
}

void VlmTeacher::keep_analysis(const Query& q, const StageRecord& rec) const {
  if (!store_) return;
  try {
    store_->put_analysis(q.analysis_key, name(), rec);
  } catch (const std::exception&) {
    // Only a saving; the query goes on.
  }
}

void VlmTeacher::save(const Query& q, const QueryResult& r) const {
  StoredAnswer s;
  s.type = q.type;
  s.teacher = name();
  s.task = task_;
  s.labels = labels_;
  s.actions = q.actions;
  s.values = r.values;
  s.per_transition = q.type == "rating" && (r.values.size() > 1 || q.frames.size() > 1);
  s.answer = r.answer;
  try {
    store_->put_answer(q.key, s, q.type == "rating" ? q.frames : std::vector<std::vector<uint8_t>>{});
  } catch (const std::exception& ex) {
    // The answer is still returned; only its copy on disk is missing.
    std::fprintf(stderr, "erlvlm: warning: answer store %s: %s\n", store_->dir().c_str(), ex.what());
  }
}

// Runs job(connection, i) for i in [0, n) on up to teacher.concurrency threads. Each worker keeps
// its connection (keep-alive) from one call to the next, so a batch every few minutes does not
// pay a new TCP + TLS handshake per request. Calls are serialised (rate/compare from several
// threads at once queue here).
void VlmTeacher::run_parallel(size_t n, const std::function<void(Connection&, size_t)>& job) {
  std::lock_guard<std::mutex> lock(run_mutex_);
  int threads = static_cast<int>(std::min<size_t>(concurrency_, n));
  if (connections_.size() < static_cast<size_t>(threads)) connections_.resize(threads);
  std::atomic<size_t> next{0};
  size_t done = 0;
  std::mutex progress_mutex;
  auto loop = [&](int index) {
    Connection c;
    c.http = connections_[index] ? std::move(connections_[index]) : client_->connect();
    c.rng.seed(static_cast<uint64_t>(seed_) * 7919 + (calls_ << 8) + index + 1);
    for (size_t i; (i = next++) < n;) {
      job(c, i);
      if (progress_) {
        std::lock_guard<std::mutex> lock(progress_mutex);
        progress_(++done, n);
      }
    }
    connections_[index] = std::move(c.http);
  };
  ++calls_;
  if (threads <= 1) {
    if (n) loop(0);
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(loop, t);
  for (auto& t : pool) t.join();
}

// --- Settings ------------------------------------------------------------------------------

// A setting that must be > 0 (an int or a double key).
double positive(const Config& c, const std::string& key) {
  const ConfigKey* k = c.schema().find(key);
  double v = k && k->type == ConfigType::Int ? static_cast<double>(c.get_int(key)) : c.get_double(key);
  if (!(v > 0)) throw Error(key + " must be greater than 0, got " + format_number(v));
  return v;
}

std::string key_env(const Config& c) {
  std::string names = c.get_string("teacher.api_key_env");
  if (!names.empty()) return names;
  return c.get_string("teacher.kind") == "gemini" ? "GEMINI_API_KEY" : "OPENAI_API_KEY";
}

VlmTeacher::VlmTeacher(const Config& c) : kind_(c.get_string("teacher.kind")), budget_(c.get_int("teacher.budget")) {
  labels_ = resolve_labels(c);
  task_ = c.get_string("task_description");
  ClientSettings cs;
  std::string url = c.get_string("teacher.base_url");
  if (url.empty())
    url = kind_ == "gemini" ? "https://generativelanguage.googleapis.com" : "https://api.openai.com/v1";
  cs.base = parse_base_url(url, "teacher.base_url");
  if (kind_ == "openai" && cs.base.path.empty()) cs.base.path = "/v1";
  std::string model = c.get_string("teacher.model");
  analysis_model_ = c.get_string("teacher.analysis_model");
  rating_model_ = c.get_string("teacher.rating_model");
  if (analysis_model_.empty()) analysis_model_ = !model.empty() ? model : kind_ == "gemini" ? "gemini-2.5-pro" : "";
  if (rating_model_.empty()) rating_model_ = !model.empty() ? model : kind_ == "gemini" ? "gemini-2.5-flash" : "";
  if (analysis_model_.empty() || rating_model_.empty())
    throw Error("teacher.kind=" + kind_ + " needs a model: set teacher.model (the name the server serves, see GET " +
                cs.base.path + "/models)");
  std::vector<std::string> keys = keys_from_env(key_env(c));
  if (kind_ == "gemini" && keys.empty())
    throw Error("teacher.kind=gemini needs an API key: set the environment variable " + key_env(c) +
                " (or name another variable in teacher.api_key_env)");
  temperature_ = c.get_double("teacher.temperature");
  max_tokens_ = static_cast<int>(c.get_int("teacher.max_output_tokens"));
  seed_ = static_cast<int>(c.get_int("teacher.seed"));
  concurrency_ = static_cast<int64_t>(positive(c, "teacher.concurrency"));
  if (c.get_int("teacher.max_retries") < 0)
    throw Error("teacher.max_retries must be >= 0, got " + std::to_string(c.get_int("teacher.max_retries")));
  cs.retry.max_retries = static_cast<int>(c.get_int("teacher.max_retries"));
  cs.retry.base_s = c.get_double("teacher.backoff_base_s");
  cs.retry.max_s = c.get_double("teacher.backoff_max_s");
  cs.retry.hint_jitter_s = std::min(1.0, cs.retry.base_s);
  cs.retry.max_hint_s = c.get_double("teacher.max_retry_wait_s");
  cs.timeout_s = positive(c, "teacher.timeout_s");
  cs.connect_timeout_s = positive(c, "teacher.connect_timeout_s");
  cs.deadline_s = positive(c, "teacher.request_deadline_s");
  cs.max_response_bytes = static_cast<size_t>(positive(c, "teacher.max_response_bytes"));
  cs.max_answer_bytes = static_cast<size_t>(positive(c, "teacher.max_answer_bytes"));
  cs.ca_cert_file = c.get_string("teacher.ca_cert_file");
  if (!cs.ca_cert_file.empty() && !std::ifstream(cs.ca_cert_file))
    throw Error("teacher.ca_cert_file: cannot read " + cs.ca_cert_file);
  cs.requests_per_minute = c.get_double("teacher.requests_per_minute");
  parse_retries_ = static_cast<int>(std::max<int64_t>(0, c.get_int("teacher.parse_retries")));
  const std::string& mode = c.get_string("teacher.constrained_output");
  cs.drop_constraint = mode == "auto";
  cs.fields.constrained = mode != "none";
  const std::string& max_field = c.get_string("teacher.max_tokens_field");
  cs.rename_max_tokens = max_field == "auto";
  cs.fields.max_tokens = max_tokens_field(max_field, cs.base);
  last_frame_only_ = c.get_string("teacher.segment_mode") == "last_frame";
  tile_columns_ = static_cast<int>(c.get_int("teacher.tile_columns"));
  wire::GeminiOptions g;
  g.safety_threshold = c.get_string("teacher.safety_threshold");
  analysis_thinking_ = static_cast<int>(c.get_int("teacher.analysis_thinking_budget"));
  rating_thinking_ = static_cast<int>(c.get_int("teacher.rating_thinking_budget"));
  analysis_thinking_level_ = c.get_string("teacher.analysis_thinking_level");
  rating_thinking_level_ = c.get_string("teacher.rating_thinking_level");
  for (const char* stage : {"analysis", "rating"}) {
    const std::string s = stage;
    if (c.get_int("teacher." + s + "_thinking_budget") >= 0 && !c.get_string("teacher." + s + "_thinking_level").empty())
      throw Error("teacher." + s + "_thinking_budget and teacher." + s +
                  "_thinking_level are both set: Gemini takes one (a budget for 2.5, a level for 3)");
  }
  reasoning_effort_ = c.get_string("teacher.reasoning_effort");
  // The key's layout is the first store version's: the cap's field name is not a generation
  // setting, so it stays "max_tokens" whichever name is sent; new settings enter only when set.
  generation_ = {{"temperature", temperature_}, {"max_tokens", max_tokens_}, {"constrained", mode},
                 {"safety", g.safety_threshold},
                 {"thinking", {analysis_thinking_, rating_thinking_}}, {"max_tokens_field", "max_tokens"}};
  if (kind_ == "openai") generation_["seed"] = seed_;
  if (!reasoning_effort_.empty()) generation_["reasoning_effort"] = reasoning_effort_;
  if (!analysis_thinking_level_.empty() || !rating_thinking_level_.empty())
    generation_["thinking_level"] = {analysis_thinking_level_, rating_thinking_level_};
  for (const char* k : {"system", "analysis", "rating", "segment_analysis", "segment_rating",
                        "pair_analysis", "pair_rating", "pair_image_1", "pair_image_2"})
    prompts_[k] = c.get_string(std::string("teacher.prompt.") + k);
  auto defs = c.get_string_list("teacher.label_definitions");
  for (size_t i = 0; i < labels_.size(); ++i)
    if (defs.size() == labels_.size()) label_definitions_ += (i ? "\n- " : "- ") + labels_[i] + ": " + defs[i];
  validate_templates();
  if (!c.get_string("teacher.cache_dir").empty())
    store_ = std::make_unique<AnswerStore>(c.get_string("teacher.cache_dir"));
  read_store_ = c.get_bool("teacher.cache_read");
  auto wire = kind_ == "gemini" ? wire::make_gemini_wire(g)
                                : wire::make_openai_wire(mode == "auto" || mode == "none" ? "json_schema" : mode);
  client_ = std::make_unique<StageClient>(std::move(cs), std::move(wire), std::move(keys));
}

}  // namespace

std::unique_ptr<Teacher> make_vlm_teacher(const Config& config) {
  return std::make_unique<VlmTeacher>(config);
}

}  // namespace erlvlm::teacher

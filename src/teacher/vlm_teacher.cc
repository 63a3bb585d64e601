// The HTTP teachers (gemini, openai): the paper's two-stage protocol (analysis with the image,
// then a constrained rating over the analysis) over a WireFormat, with concurrency, retries,
// key rotation, pacing, a budget and the answer store.
#include <httplib.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <functional>
#include <thread>

#include "erlvlm/core/error.h"
#include "erlvlm/teacher/client.h"
#include "erlvlm/teacher/prompts.h"
#include "erlvlm/teacher/store.h"
#include "erlvlm/teacher/tiling.h"
#include "internal.h"
#include "wire.h"

namespace erlvlm::teacher {

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

const char* kAnalysisMarker = "\x01analysis\x01";

std::string utc_now() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

std::string join(const std::vector<std::string>& items, const std::string& sep) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) out += (i ? sep : "") + items[i];
  return out;
}

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// "0.5", "120": a setting's value as the user wrote it, for error texts.
std::string number(double v) { return json(v).dump(); }

// What logs, errors and the store keep of a text too long to keep whole.
std::string excerpt(const std::string& text, size_t max = 2000) {
  if (text.size() <= max) return text;
  return text.substr(0, max) + "... [" + std::to_string(text.size()) + " bytes]";
}

// An error text from a server, made one line.
std::string one_line(std::string text) {
  for (auto& c : text)
    if (c == '\n' || c == '\r' || c == '\t') c = ' ';
  return text;
}

// Stops a client when its request is not over by the deadline: stop() shuts the socket down, so
// the read in progress fails. The read timeout alone lets a server that trickles its answer (or
// its headers) hold a request for ever.
class DeadlineGuard {
 public:
  DeadlineGuard(httplib::Client& client, double seconds)
      : thread_([this, &client, seconds] {
          std::unique_lock<std::mutex> lock(mutex_);
          if (!cv_.wait_for(lock, std::chrono::duration<double>(seconds), [this] { return done_; })) {
            fired_ = true;
            client.stop();
          }
        }) {}
  ~DeadlineGuard() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
    }
    cv_.notify_one();
    thread_.join();
  }
  bool fired() {
    std::lock_guard<std::mutex> lock(mutex_);
    return fired_;
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  bool done_ = false, fired_ = false;
  std::thread thread_;  // declared last: it starts once the fields above exist
};

// One HTTP exchange as call_stage sees it.
struct Exchange {
  int status = 0;  // 0: no response (see error)
  wire::Headers headers;  // lower-case names
  std::string body;
  httplib::Error error = httplib::Error::Success;
  bool too_large = false;      // the body passed teacher.max_response_bytes: cut off
  bool past_deadline = false;  // stopped at teacher.request_deadline_s
  double silent_s = 0;         // on failure: time since the server last sent anything
};

// One query of the protocol, before it is asked: the stage-1 parts and the stage-2 prompt with
// a marker where the analysis goes.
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
};

struct QueryResult {
  Failure failure = Failure::None;
  std::string error;
  std::vector<StageRecord> stages;
  std::vector<int> values;
  double latency_s = 0;
  int64_t input_tokens = 0, output_tokens = 0;
  bool cached = false, counted = false;
  std::string key;
};

struct Worker {
  std::unique_ptr<httplib::Client> client;
  std::mt19937_64 rng;
};

class VlmTeacher : public Teacher {
 public:
  explicit VlmTeacher(const Config& c)
      : kind_(c.get_string("teacher.kind")),
        keys_(keys_from_env(key_env(c))),
        limiter_(c.get_double("teacher.requests_per_minute")),
        budget_(c.get_int("teacher.budget")) {
    labels_ = resolve_labels(c);
    task_ = c.get_string("task_description");
    std::string url = c.get_string("teacher.base_url");
    if (url.empty())
      url = kind_ == "gemini" ? "https://generativelanguage.googleapis.com" : "https://api.openai.com/v1";
    base_ = parse_base_url(url, "teacher.base_url");
    if (kind_ == "openai" && base_.path.empty()) base_.path = "/v1";
    std::string model = c.get_string("teacher.model");
    analysis_model_ = c.get_string("teacher.analysis_model");
    rating_model_ = c.get_string("teacher.rating_model");
    if (analysis_model_.empty()) analysis_model_ = !model.empty() ? model : kind_ == "gemini" ? "gemini-2.5-pro" : "";
    if (rating_model_.empty()) rating_model_ = !model.empty() ? model : kind_ == "gemini" ? "gemini-2.5-flash" : "";
    if (analysis_model_.empty() || rating_model_.empty())
      throw Error("teacher.kind=" + kind_ + " needs a model: set teacher.model (the name the server serves, see GET " +
                  base_.path + "/models)");
    if (kind_ == "gemini" && keys_.size() == 0)
      throw Error("teacher.kind=gemini needs an API key: set the environment variable " + key_env(c) +
                  " (or name another variable in teacher.api_key_env)");
    temperature_ = c.get_double("teacher.temperature");
    max_tokens_ = static_cast<int>(c.get_int("teacher.max_output_tokens"));
    seed_ = static_cast<int>(c.get_int("teacher.seed"));
    concurrency_ = static_cast<int64_t>(positive(c, "teacher.concurrency"));
    if (c.get_int("teacher.max_retries") < 0)
      throw Error("teacher.max_retries must be >= 0, got " + std::to_string(c.get_int("teacher.max_retries")));
    retry_.max_retries = static_cast<int>(c.get_int("teacher.max_retries"));
    retry_.base_s = c.get_double("teacher.backoff_base_s");
    retry_.max_s = c.get_double("teacher.backoff_max_s");
    retry_.hint_jitter_s = std::min(1.0, retry_.base_s);
    retry_.max_hint_s = c.get_double("teacher.max_retry_wait_s");
    timeout_s_ = positive(c, "teacher.timeout_s");
    connect_timeout_s_ = positive(c, "teacher.connect_timeout_s");
    deadline_s_ = positive(c, "teacher.request_deadline_s");
    max_response_bytes_ = static_cast<size_t>(positive(c, "teacher.max_response_bytes"));
    max_answer_bytes_ = static_cast<size_t>(positive(c, "teacher.max_answer_bytes"));
    ca_cert_file_ = c.get_string("teacher.ca_cert_file");
    if (!ca_cert_file_.empty() && !std::ifstream(ca_cert_file_))
      throw Error("teacher.ca_cert_file: cannot read " + ca_cert_file_);
    parse_retries_ = static_cast<int>(std::max<int64_t>(0, c.get_int("teacher.parse_retries")));
    std::string mode = c.get_string("teacher.constrained_output");
    auto_constraint_ = mode == "auto";
    constrained_ = mode != "none";
    last_frame_only_ = c.get_string("teacher.segment_mode") == "last_frame";
    tile_columns_ = static_cast<int>(c.get_int("teacher.tile_columns"));
    wire::GeminiOptions g;
    g.safety_threshold = c.get_string("teacher.safety_threshold");
    analysis_thinking_ = static_cast<int>(c.get_int("teacher.analysis_thinking_budget"));
    rating_thinking_ = static_cast<int>(c.get_int("teacher.rating_thinking_budget"));
    const std::string& max_field = c.get_string("teacher.max_tokens_field");
    wire_ = kind_ == "gemini" ? wire::make_gemini_wire(g)
                              : wire::make_openai_wire(auto_constraint_ ? "json_schema" : mode, max_field);
    generation_ = {{"temperature", temperature_}, {"max_tokens", max_tokens_}, {"constrained", mode},
                   {"safety", g.safety_threshold},
                   {"thinking", {analysis_thinking_, rating_thinking_}}, {"max_tokens_field", max_field}};
    if (kind_ == "openai") generation_["seed"] = seed_;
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
  }

  std::string name() const override { return kind_ + ":" + rating_model_; }

  TeacherStats stats() const override {
    std::lock_guard<std::mutex> lock(stats_mutex_);
    TeacherStats s = stats_;
    s.budget_used = budget_.used();
    return s;
  }

  // What the store recorded as sent counts too: queries paid after the run's last checkpoint.
  void restore_budget_used(int64_t used) override {
    budget_.set_used(std::max(used, store_ ? store_->sent_count() : int64_t{0}));
  }

  std::vector<RatingAnswer> rate(const std::vector<Segment>& segments) override {
    std::vector<RatingAnswer> out(segments.size());
    run_parallel(segments.size(), [&](Worker& w, size_t i) {
      QueryResult r;
      try {
        Query q = rating_query(segments[i]);
        r = run_query(w, q);
      } catch (const std::exception& e) {
        r.failure = Failure::BadRequest;
        r.error = e.what();
      }
      auto& a = out[i];
      copy_common(r, a);
      if (r.failure == Failure::None) {
        a.rating = r.values.back();
        a.label = labels_[*a.rating];
        if (r.values.size() > 1 || segments[i].frames.size() > 1) a.transition_ratings = r.values;
        if (last_frame_only_) a.transition_ratings.clear();
      }
    });
    return out;
  }

  std::vector<PreferenceAnswer> compare(const std::vector<Segment>& first,
                                        const std::vector<Segment>& second) override {
    if (first.size() != second.size()) throw Error("compare: the two segment lists differ in size");
    std::vector<PreferenceAnswer> out(first.size());
    run_parallel(first.size(), [&](Worker& w, size_t i) {
      QueryResult r;
      try {
        r = run_query(w, preference_query(first[i], second[i]));
      } catch (const std::exception& e) {
        r.failure = Failure::BadRequest;
        r.error = e.what();
      }
      copy_common(r, out[i]);
      if (r.failure == Failure::None) out[i].preference = r.values[0];
    });
    return out;
  }

 private:
  // A setting that must be > 0 (an int or a double key).
  static double positive(const Config& c, const std::string& key) {
    const ConfigKey* k = c.schema().find(key);
    double v = k && k->type == ConfigType::Int ? static_cast<double>(c.get_int(key)) : c.get_double(key);
    if (!(v > 0)) throw Error(key + " must be greater than 0, got " + number(v));
    return v;
  }

  static std::string key_env(const Config& c) {
    std::string names = c.get_string("teacher.api_key_env");
    if (!names.empty()) return names;
    return c.get_string("teacher.kind") == "gemini" ? "GEMINI_API_KEY" : "OPENAI_API_KEY";
  }

  template <class Answer>
  static void copy_common(const QueryResult& r, Answer& a) {
    a.failure = r.failure;
    a.error = r.error;
    a.stages = r.stages;
    a.latency_s = r.latency_s;
    a.input_tokens = r.input_tokens;
    a.output_tokens = r.output_tokens;
    a.cached = r.cached;
    a.counted_against_budget = r.counted;
    a.key = r.key;
  }

  PromptVars base_vars() const {
    return {{"task", task_}, {"labels", join(labels_, ", ")}, {"label_definitions", label_definitions_},
            {"analysis", kAnalysisMarker}};
  }

  static void add_segment_vars(PromptVars& v, const Segment& s, const std::string& suffix) {
    v["n_frames" + suffix] = std::to_string(s.frames.size());
    v["n_transitions" + suffix] = std::to_string(s.frames.empty() ? 0 : s.frames.size() - 1);
    v["actions" + suffix] = s.actions.empty() ? "(not given)" : join(s.actions, ", ");
  }

  // Renders every template once with dummy values so a bad placeholder fails before any work.
  void validate_templates() const {
    PromptVars v = base_vars();
    Segment dummy;
    dummy.frames.resize(2);
    add_segment_vars(v, dummy, "");
    add_segment_vars(v, dummy, "_1");
    add_segment_vars(v, dummy, "_2");
    for (const auto& [k, t] : prompts_) render_template(t, v, "teacher.prompt." + k);
  }

  std::vector<uint8_t> segment_image(const Segment& s) const {
    if (s.frames.empty()) throw Error("a segment has no frames");
    if (s.frames.size() == 1 || last_frame_only_) return encode_png(s.frames.back());
    return encode_png(tile_frames(s.frames, tile_columns_));
  }

  Query rating_query(const Segment& s) const {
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
    return q;
  }

  Query preference_query(const Segment& a, const Segment& b) const {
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
    return q;
  }

  // Stage 1 alone (kept so that a query whose rating stage failed does not pay for its analysis
  // again), and the whole query.
  json analysis_key_fields(const Query& q) const {
    json images = json::array();
    for (const auto& img : q.images) images.push_back(sha256_hex(img.data(), img.size()));
    return {{"teacher", kind_}, {"analysis_model", analysis_model_}, {"generation", generation_},
            {"system", prompts_.at("system")}, {"texts", q.texts}, {"images", images}};
  }
  std::string analysis_key(const Query& q) const {
    json k = analysis_key_fields(q);
    k["stage"] = "analysis";
    return sha256_hex(k.dump());
  }
  std::string query_key(const Query& q) const {
    json k = analysis_key_fields(q);
    k.update({{"rating_model", rating_model_}, {"type", q.type}, {"rating_prompt", q.rating_prompt},
              {"choices", q.choices}, {"list_size", q.list_size}});
    return sha256_hex(k.dump());
  }

  // The analysis text of an earlier query with the same stage 1, if the store has it.
  bool reuse_analysis(const Query& q, QueryResult& r, wire::StageReply& reply) const {
    if (!store_ || !read_store_) return false;
    auto e = store_->get(analysis_key(q));
    if (!e || !e->contains("text")) return false;
    StageRecord rec;
    rec.name = "analysis";
    rec.model = e->value("model", "");
    rec.text = (*e)["text"];
    r.stages.push_back(rec);
    reply = {};
    reply.text = rec.text;
    return true;
  }

  void keep_analysis(const Query& q, const StageRecord& rec) const {
    if (!store_) return;
    try {
      store_->put(analysis_key(q),
                  {{"type", "analysis"}, {"teacher", name()}, {"model", rec.model}, {"text", rec.text},
                   {"latency_s", rec.latency_s}, {"input_tokens", rec.input_tokens},
                   {"output_tokens", rec.output_tokens}, {"time", utc_now()}},
                  {});
    } catch (const std::exception&) {
      // Only a saving; the query goes on.
    }
  }

  QueryResult from_store(const json& e) const {
    QueryResult r;
    r.cached = true;
    r.key = e.value("key", "");
    for (const auto& s : e["stages"]) {
      StageRecord st;
      st.name = s.value("name", "");
      st.model = s.value("model", "");
      st.text = s.value("text", "");
      st.latency_s = s.value("latency_s", 0.0);
      st.input_tokens = s.value("input_tokens", int64_t{0});
      st.output_tokens = s.value("output_tokens", int64_t{0});
      r.stages.push_back(st);
    }
    r.values = e["values"].get<std::vector<int>>();
    return r;
  }

  void save(const Query& q, const QueryResult& r) const {
    json stages = json::array();
    for (const auto& s : r.stages)
      stages.push_back({{"name", s.name}, {"model", s.model}, {"text", s.text}, {"latency_s", s.latency_s},
                        {"input_tokens", s.input_tokens}, {"output_tokens", s.output_tokens},
                        {"attempts", s.attempts}});
    json e = {{"type", q.type}, {"teacher", name()}, {"task", task_}, {"labels", labels_},
              {"values", r.values}, {"stages", stages}, {"analysis", r.stages.empty() ? "" : r.stages[0].text},
              {"latency_s", r.latency_s}, {"input_tokens", r.input_tokens},
              {"output_tokens", r.output_tokens}, {"time", utc_now()}, {"actions", q.actions}};
    if (q.type == "rating") {
      e["rating"] = r.values.back();
      e["label"] = labels_[r.values.back()];
      if (r.values.size() > 1 || q.frames.size() > 1) e["transition_ratings"] = r.values;
    } else {
      e["preference"] = r.values[0];
    }
    try {
      store_->put(r.key, e, q.type == "rating" ? q.frames : std::vector<std::vector<uint8_t>>{});
    } catch (const std::exception& ex) {
      // The answer is still returned; only its copy on disk is missing.
      std::fprintf(stderr, "erlvlm: warning: answer store %s: %s\n", store_->dir().c_str(), ex.what());
    }
  }

  void record_failure(const Query& q, const QueryResult& r) {
    {
      std::lock_guard<std::mutex> lock(stats_mutex_);
      ++stats_.failures[failure_name(r.failure)];
    }
    if (!store_) return;
    json stages = json::array();
    for (const auto& s : r.stages) stages.push_back({{"name", s.name}, {"text", s.text}, {"attempts", s.attempts}});
    store_->record_failure({{"key", r.key}, {"type", q.type}, {"teacher", name()}, {"task", task_},
                            {"failure", failure_name(r.failure)}, {"error", r.error}, {"stages", stages},
                            {"time", utc_now()}});
  }

  QueryResult run_query(Worker& w, const Query& q) {
    auto start = Clock::now();
    QueryResult r;
    r.key = query_key(q);
    {
      std::lock_guard<std::mutex> lock(stats_mutex_);
      ++stats_.queries;
    }
    if (store_ && read_store_) {
      if (auto e = store_->get(r.key)) {
        try {
          QueryResult hit = from_store(*e);
          const int lo = q.type == "rating" ? 0 : -1, hi = q.type == "rating" ? num_ratings() - 1 : 1;
          bool valid = !hit.values.empty();
          for (int v : hit.values) valid = valid && v >= lo && v <= hi;
          if (valid) {
            std::lock_guard<std::mutex> lock(stats_mutex_);
            ++stats_.cache_hits;
            return hit;
          }
        } catch (const json::exception&) {
          // An entry of another shape (hand-edited, older format): ask again and overwrite it.
        }
      }
    }
    if (!budget_.try_take()) {
      r.failure = Failure::Budget;
      r.error = "query budget of " + std::to_string(budget_.limit()) + " spent (teacher.budget)";
      record_failure(q, r);
      return r;
    }
    r.counted = true;
    if (store_) store_->record_sent(r.key);  // before the request: a kill after it still counts it
    auto finish = [&](Failure f, std::string error) {
      r.failure = f;
      r.error = std::move(error);
      r.latency_s = seconds_since(start);
      for (const auto& s : r.stages) {
        r.input_tokens += s.input_tokens;
        r.output_tokens += s.output_tokens;
      }
      if (f != Failure::None) record_failure(q, r);
      else if (store_) save(q, r);
      return r;
    };
    wire::StageRequest analysis = stage_request(analysis_model_);
    analysis.thinking_budget = analysis_thinking_;
    for (size_t i = 0; i < q.texts.size(); ++i) {
      if (!q.texts[i].empty()) analysis.parts.push_back({q.texts[i], nullptr});
      if (i < q.images.size()) analysis.parts.push_back({"", &q.images[i]});
    }
    wire::StageReply reply;
    if (!reuse_analysis(q, r, reply)) {
      reply = call_stage(w, analysis, "analysis", r);
      if (reply.failure != Failure::None) return finish(reply.failure, "analysis: " + reply.error);
      keep_analysis(q, r.stages.back());
    }
    std::string prompt = q.rating_prompt;
    size_t at = prompt.find(kAnalysisMarker);
    while (at != std::string::npos) {
      prompt.replace(at, std::strlen(kAnalysisMarker), reply.text);
      at = prompt.find(kAnalysisMarker, at + reply.text.size());
    }
    wire::StageRequest rating = stage_request(rating_model_);
    rating.thinking_budget = rating_thinking_;
    rating.parts.push_back({prompt, nullptr});
    rating.constraint = q.constraint;
    rating.choices = q.choices;
    rating.list_size = q.list_size;
    std::string why;
    for (int p = 0; p <= parse_retries_; ++p) {
      reply = call_stage(w, rating, "rating", r);
      if (reply.failure != Failure::None) return finish(reply.failure, "rating: " + reply.error);
      why = q.parse(reply.text, r.values);
      if (why.empty()) return finish(Failure::None, "");
    }
    return finish(Failure::OutOfScale, "rating: " + why);
  }

  wire::StageRequest stage_request(const std::string& model) const {
    wire::StageRequest s;
    s.model = model;
    s.system = prompts_.at("system");
    s.temperature = temperature_;
    s.max_tokens = max_tokens_;
    s.seed = seed_;
    return s;
  }

  // One stage with retries; appends its record to r.stages.
  wire::StageReply call_stage(Worker& w, wire::StageRequest req, const std::string& name, QueryResult& r) {
    bool raised = false;  // a cut-off answer is asked once more with twice the token cap
    StageRecord rec;
    rec.name = name;
    rec.model = req.model;
    auto start = Clock::now();
    wire::StageReply reply;
    const std::string path = wire_->path(base_.path, req.model);
    for (int attempt = 0;; ++attempt) {
      limiter_.acquire();
      int k = keys_.size() ? keys_.acquire() : -2;
      if (k == -1) {
        std::string last = reply.error;
        bool quota = reply.failure == Failure::RateLimited;
        reply = {};
        reply.failure = quota ? Failure::RateLimited : Failure::Auth;
        reply.error = "every API key was refused or has run out of quota" +
                      (last.empty() ? std::string() : " (last: " + last + ")");
        break;
      }
      bool constrained = constrained_.load() && req.constraint != wire::Constraint::None;
      httplib::Headers headers;
      for (const auto& [h, v] : wire_->auth(k >= 0 ? keys_.key(k) : "")) headers.emplace(h, v);
      std::string body = wire_->body(req, constrained).dump(-1, ' ', false, json::error_handler_t::replace);
      Exchange x = post(w, path, std::move(headers), std::move(body));
      ++rec.attempts;
      {
        std::lock_guard<std::mutex> lock(stats_mutex_);
        ++stats_.requests;
        if (attempt > 0) ++stats_.retries;
      }
      int status = x.status;
      if (status == 0) {
        reply = transport_failure(x);
        w.client = make_client();  // a fresh connection after a transport failure
      } else {
        reply = wire_->parse(status, x.headers, x.body);
        vet_answer(reply);
      }
      reply.error = one_line(keys_.redact(reply.error));
      rec.input_tokens += reply.input_tokens;
      rec.output_tokens += reply.output_tokens;
      rec.text = reply.text;
      if (reply.failure == Failure::None) break;
      if (reply.failure == Failure::Truncated && !raised) {
        raised = true;
        req.max_tokens *= 2;
        continue;
      }
      if (reply.constraint_rejected && auto_constraint_ && constrained) {
        constrained_ = false;  // this server does not take the constrained-output fields
        --attempt;
        continue;
      }
      if ((reply.key_invalid || reply.key_exhausted) && k >= 0) {
        keys_.disable(k);
        if (reply.key_exhausted) reply.failure = Failure::RateLimited;
        if (attempt < retry_.max_retries) continue;  // the next key, if any
        break;
      }
      if (!reply.retryable || attempt >= retry_.max_retries) break;
      double wait;
      if (reply.retry_after_s >= 0) {
        if (reply.retry_after_s > retry_.max_hint_s) {
          reply.error += " (server asks to wait " + std::to_string(static_cast<int>(reply.retry_after_s)) +
                         " s, more than teacher.max_retry_wait_s)";
          break;
        }
        wait = retry_.after_hint(reply.retry_after_s, w.rng);
      } else {
        wait = retry_.backoff(attempt, w.rng);
      }
      if (status == 429 && k >= 0) keys_.cooldown(k, wait);  // acquire() waits it out, or takes another key
      else std::this_thread::sleep_for(std::chrono::duration<double>(wait));
    }
    if (reply.failure != Failure::None && rec.attempts > 1)
      reply.error += " (after " + std::to_string(rec.attempts) + " attempts)";
    rec.latency_s = seconds_since(start);
    r.stages.push_back(rec);
    return reply;
  }

  // One POST, bounded: the body is read up to teacher.max_response_bytes (then the transfer is
  // cancelled), and the whole request is stopped at teacher.request_deadline_s.
  Exchange post(Worker& w, const std::string& path, httplib::Headers headers, std::string body) const {
    Exchange x;
    httplib::Request req;
    req.method = "POST";
    req.path = path;
    req.headers = std::move(headers);
    req.headers.emplace("Content-Type", "application/json");
    req.body = std::move(body);
    auto last_heard = Clock::now();
    req.response_handler = [&](const httplib::Response&) {
      last_heard = Clock::now();
      return true;
    };
    req.content_receiver = [&](const char* data, size_t n, uint64_t, uint64_t) {
      last_heard = Clock::now();
      if (x.body.size() + n > max_response_bytes_) {
        x.too_large = true;
        return false;
      }
      x.body.append(data, n);
      return true;
    };
    httplib::Result res = [&] {
      DeadlineGuard guard(*w.client, deadline_s_);
      httplib::Result r = w.client->send(req);
      x.past_deadline = !r && guard.fired();
      return r;
    }();
    if (!res) {
      x.error = res.error();
      x.silent_s = seconds_since(last_heard);
      return x;
    }
    x.status = res->status;
    for (const auto& [h, v] : res->headers) {
      std::string l = h;
      for (auto& ch : l) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      x.headers[l] = v;
    }
    return x;
  }

  // A request that got no (whole) response. httplib reports a read timeout and a connection
  // closed mid-response alike (Error::Read); the silence before it tells them apart.
  wire::StageReply transport_failure(const Exchange& x) const {
    wire::StageReply r;
    r.retryable = true;
    const std::string where = base_.scheme_host_port + ": ";
    if (x.too_large) {
      r.failure = Failure::TooLarge;
      r.retryable = false;
      r.error = where + "response body over teacher.max_response_bytes=" + std::to_string(max_response_bytes_) +
                " (cut off)";
    } else if (x.past_deadline) {
      r.failure = Failure::Timeout;
      r.error = where + "no complete answer within teacher.request_deadline_s=" + number(deadline_s_);
    } else if (x.error == httplib::Error::Read && x.silent_s >= 0.9 * timeout_s_) {
      r.failure = Failure::Timeout;
      r.error = where + "no answer within teacher.timeout_s=" + number(timeout_s_);
    } else if (x.error == httplib::Error::ConnectionTimeout) {
      r.failure = Failure::Timeout;
      r.error = where + "no connection within teacher.connect_timeout_s=" + number(connect_timeout_s_);
    } else {
      r.failure = Failure::Transport;
      r.error = where + httplib::to_string(x.error) +
                (x.error == httplib::Error::Read ? " (connection closed before the response was complete)"
                 : x.error == httplib::Error::Connection
                     ? " (cannot connect: is the server running, is teacher.base_url right?)"
                     : "");
    }
    return r;
  }

  // An answer is never edited: one too long to use, or one that holds an API key (a proxy
  // echoing it), becomes a failure, and only then is its text cut and redacted for the logs.
  void vet_answer(wire::StageReply& reply) const {
    if (reply.failure == Failure::None) {
      if (reply.text.size() > max_answer_bytes_) {
        reply.failure = Failure::TooLarge;
        reply.error = "answer of " + std::to_string(reply.text.size()) +
                      " bytes, over teacher.max_answer_bytes=" + std::to_string(max_answer_bytes_);
      } else if (keys_.appears_in(reply.text)) {
        reply.failure = Failure::Malformed;
        reply.error = "the answer holds the API key (a proxy echoing it?); not used";
      } else {
        return;
      }
      reply.retryable = false;
    }
    reply.text = excerpt(keys_.redact(reply.text));
  }

  std::unique_ptr<httplib::Client> make_client() const {
    auto c = std::make_unique<httplib::Client>(base_.scheme_host_port);
    auto set = [](double s, time_t& sec, time_t& usec) {
      sec = static_cast<time_t>(s);
      usec = static_cast<time_t>((s - static_cast<double>(sec)) * 1e6);
    };
    time_t s, us;
    set(connect_timeout_s_, s, us);
    c->set_connection_timeout(s, us);
    set(timeout_s_, s, us);
    c->set_read_timeout(s, us);
    c->set_write_timeout(s, us);
    if (!ca_cert_file_.empty()) c->set_ca_cert_path(ca_cert_file_);
    c->set_keep_alive(true);
    c->set_tcp_nodelay(true);  // without it Nagle + delayed ACK add ~40 ms to a small request
    return c;
  }

  // Runs job(worker, i) for i in [0, n) on up to teacher.concurrency threads. Each worker keeps
  // its connection (keep-alive) from one call to the next, so a batch every few minutes does not
  // pay a new TCP + TLS handshake per request. Calls are serialised (rate/compare from several
  // threads at once queue here).
  void run_parallel(size_t n, const std::function<void(Worker&, size_t)>& job) {
    std::lock_guard<std::mutex> lock(run_mutex_);
    int threads = static_cast<int>(std::min<size_t>(concurrency_, n));
    if (clients_.size() < static_cast<size_t>(threads)) clients_.resize(threads);
    std::atomic<size_t> next{0};
    size_t done = 0;
    std::mutex progress_mutex;
    auto loop = [&](int index) {
      Worker w;
      w.client = clients_[index] ? std::move(clients_[index]) : make_client();
      w.rng.seed(static_cast<uint64_t>(seed_) * 7919 + (calls_ << 8) + index + 1);
      for (size_t i; (i = next++) < n;) {
        job(w, i);
        if (progress_) {
          std::lock_guard<std::mutex> lock(progress_mutex);
          progress_(++done, n);
        }
      }
      clients_[index] = std::move(w.client);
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

  std::string kind_;
  BaseUrl base_;
  std::string analysis_model_, rating_model_;
  double temperature_ = 0;
  int max_tokens_ = 1024, seed_ = 0;
  int analysis_thinking_ = -1, rating_thinking_ = -1;
  int64_t concurrency_ = 1;
  RetryPolicy retry_;
  double timeout_s_ = 120, connect_timeout_s_ = 10, deadline_s_ = 600;
  size_t max_response_bytes_ = 8 << 20, max_answer_bytes_ = 128 << 10;
  std::string ca_cert_file_;
  int parse_retries_ = 1;
  bool auto_constraint_ = true;
  std::atomic<bool> constrained_{true};
  bool last_frame_only_ = false;
  int tile_columns_ = 4;
  std::map<std::string, std::string> prompts_;
  std::string label_definitions_;
  json generation_;
  std::unique_ptr<wire::WireFormat> wire_;
  KeyPool keys_;
  RateLimiter limiter_;
  Budget budget_;
  std::unique_ptr<AnswerStore> store_;
  bool read_store_ = true;  // false: every query is asked again (its answer is still stored)
  mutable std::mutex stats_mutex_;
  TeacherStats stats_;
  std::mutex run_mutex_;
  std::vector<std::unique_ptr<httplib::Client>> clients_;  // one per worker, kept between calls
  uint64_t calls_ = 0;
};

}  // namespace

std::unique_ptr<Teacher> make_vlm_teacher(const Config& config) {
  return std::make_unique<VlmTeacher>(config);
}

}  // namespace erlvlm::teacher

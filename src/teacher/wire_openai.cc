// OpenAI-compatible /v1/chat/completions (see ../shared/VLM_APIS.md section 2): OpenAI, vLLM,
// llama.cpp llama-server, Ollama, LM Studio, Gemini's OpenAI endpoint.
#include <regex>

#include "erlvlm/teacher/client.h"
#include "wire.h"

namespace erlvlm::teacher::wire {

using nlohmann::json;

namespace {

json rating_schema(const StageRequest& req) {
  json item = {{"type", "string"}, {"enum", req.choices}};
  if (req.constraint == Constraint::OneOf)
    return {{"type", "object"},
            {"properties", {{"rating", item}}},
            {"required", {"rating"}},
            {"additionalProperties", false}};
  return {{"type", "object"},
          {"properties",
           {{"ratings",
             {{"type", "array"}, {"items", item}, {"minItems", req.list_size},
              {"maxItems", req.list_size}}}}},
          {"required", {"ratings"}},
          {"additionalProperties", false}};
}

// The request field a 400 refuses. OpenAI names it in error.param with code
// unsupported_parameter / unsupported_value; proxies that drop `param` keep the message
// ("Unsupported parameter: 'max_tokens' is not supported with this model."); older servers only
// say which constrained-output field they do not know.
std::string refused_field(const json& e, const std::string& message) {
  std::string param = e.contains("param") && e["param"].is_string() ? e["param"].get<std::string>() : "";
  std::string code = e.contains("code") && e["code"].is_string() ? e["code"].get<std::string>() : "";
  if (code != "unsupported_parameter" && code != "unsupported_value") param.clear();
  static const std::regex quoted(R"(Unsupported (?:parameter|value): '([A-Za-z_.]+)')");
  std::smatch m;
  if (param.empty() && std::regex_search(message, m, quoted)) param = m[1].str();
  for (const char* f : {"response_format", "json_schema", "guided", "structured_outputs", "grammar"})
    if (param.rfind(f, 0) == 0 || (param.empty() && message.find(f) != std::string::npos)) return kConstraintField;
  return param.substr(0, param.find('.'));
}

class OpenAiWire : public WireFormat {
 public:
  explicit OpenAiWire(std::string mode) : mode_(std::move(mode)) {}

  std::string path(const std::string& prefix, const std::string&) const override {
    return prefix + "/chat/completions";
  }

  json body(const StageRequest& req) const override {
    json content = json::array();
    for (const auto& p : req.parts) {
      if (p.png)
        content.push_back({{"type", "image_url"},
                           {"image_url", {{"url", "data:image/png;base64," + base64_encode(*p.png)}}}});
      else
        content.push_back({{"type", "text"}, {"text", p.text}});
    }
    json messages = json::array();
    if (!req.system.empty()) messages.push_back({{"role", "system"}, {"content", req.system}});
    messages.push_back({{"role", "user"}, {"content", content}});
    json b = {{"model", req.model}, {"messages", messages}, {req.fields.max_tokens, req.max_tokens}};
    if (req.fields.temperature) b["temperature"] = req.temperature;
    if (req.fields.seed) b["seed"] = req.seed;
    if (!req.reasoning_effort.empty()) b["reasoning_effort"] = req.reasoning_effort;
    if (!req.fields.constrained || req.constraint == Constraint::None) return b;
    if (mode_ == "guided_choice") {
      if (req.constraint == Constraint::OneOf) b["guided_choice"] = req.choices;
      else b["guided_json"] = rating_schema(req);
    } else if (mode_ == "structured_outputs") {
      if (req.constraint == Constraint::OneOf) b["structured_outputs"] = {{"choice", req.choices}};
      else b["structured_outputs"] = {{"json", rating_schema(req)}};
    } else {
      b["response_format"] = {{"type", "json_schema"},
                              {"json_schema", {{"name", "rating"}, {"strict", true},
                                               {"schema", rating_schema(req)}}}};
    }
    return b;
  }

  Headers auth(const std::string& key) const override {
    if (key.empty()) return {};
    return {{"authorization", "Bearer " + key}};
  }

  StageReply parse(int status, const Headers& headers, const std::string& body) const override {
    StageReply r;
    json j;
    bool is_json = true;
    try {
      j = json::parse(body);
    } catch (const json::exception&) {
      is_json = false;
    }
    if (status != 200 || (is_json && (j.contains("error") || j.value("object", "") == "error"))) {
      classify_status(status == 200 ? 500 : status, r);
      std::string message, code;
      const json& e = is_json && j.contains("error") && j["error"].is_object() ? j["error"] : j;
      if (is_json) {
        if (e.contains("message") && e["message"].is_string()) message = e["message"];
        if (e.contains("code") && e["code"].is_string()) code = e["code"];
      }
      r.error = "HTTP " + std::to_string(status) + (code.empty() ? "" : " " + code) +
                (message.empty() ? "" : ": " + message.substr(0, 200));
      if (code == "insufficient_quota") {
        r.key_exhausted = true;
        r.retryable = true;  // with another key, if any
      }
      auto h = headers.find("retry-after-ms");
      if (h != headers.end()) r.retry_after_s = std::atof(h->second.c_str()) / 1000.0;
      else if ((h = headers.find("retry-after")) != headers.end())
        r.retry_after_s = std::atof(h->second.c_str());
      if (status == 400) r.refused = refused_field(is_json ? e : json::object(), message);
      return r;
    }
    if (!is_json) {
      r.failure = Failure::Malformed;
      r.retryable = true;
      r.error = "response is not JSON";
      return r;
    }
    if (j.contains("usage") && j["usage"].is_object()) {
      const json& u = j["usage"];
      r.input_tokens = token_count(u, "prompt_tokens");
      r.output_tokens = token_count(u, "completion_tokens");  // reasoning tokens included
      if (u.contains("completion_tokens_details") && u["completion_tokens_details"].is_object())
        r.reasoning_tokens = token_count(u["completion_tokens_details"], "reasoning_tokens");
    }
    if (!j.contains("choices") || !j["choices"].is_array() || j["choices"].empty() ||
        !j["choices"][0].contains("message")) {
      r.failure = Failure::Malformed;
      r.retryable = true;
      r.error = "response has no choices[0].message";
      return r;
    }
    const auto& c = j["choices"][0];
    const auto& m = c["message"];
    std::string finish = c.contains("finish_reason") && c["finish_reason"].is_string()
                             ? c["finish_reason"].get<std::string>() : "stop";
    if (m.contains("content") && m["content"].is_string()) r.text = m["content"];
    if (m.contains("refusal") && m["refusal"].is_string()) {
      r.failure = Failure::Blocked;
      r.error = "refusal: " + m["refusal"].get<std::string>().substr(0, 200);
    } else if (finish == "content_filter") {
      r.failure = Failure::Blocked;
      r.error = "no clean answer: finish_reason content_filter";
    } else if (finish == "length") {
      r.failure = Failure::Truncated;
      r.error = "answer cut off at max_tokens (raise teacher.max_output_tokens)";
    } else if (r.text.find_first_not_of(" \t\r\n") == std::string::npos) {
      r.failure = Failure::Empty;
      r.error = "answer has no text";
    }
    return r;
  }

 private:
  std::string mode_;
};

}  // namespace

std::unique_ptr<WireFormat> make_openai_wire(const std::string& constrained_mode) {
  return std::make_unique<OpenAiWire>(constrained_mode);
}

}  // namespace erlvlm::teacher::wire

// Gemini REST v1beta generateContent (see ../shared/VLM_APIS.md section 1).
#include <regex>

#include "erlvlm/teacher/client.h"
#include "wire.h"

namespace erlvlm::teacher::wire {

using nlohmann::json;

void classify_status(int status, StageReply& r) {
  if (status == 401 || status == 403) {
    r.failure = Failure::Auth;
    r.key_invalid = true;
  } else if (status == 429) {
    r.failure = Failure::RateLimited;
    r.retryable = true;
  } else if (status == 408 || status == 409) {
    r.failure = Failure::Timeout;
    r.retryable = true;
  } else if (status >= 500) {
    r.failure = Failure::ServerError;
    r.retryable = true;
  } else {
    r.failure = Failure::BadRequest;
  }
}

double parse_seconds(const std::string& text) {
  static const std::regex re(R"((\d+(?:\.\d+)?)\s*(ms|s)\b)");
  std::smatch m;
  if (!std::regex_search(text, m, re)) return -1;
  double v = std::stod(m[1].str());
  return m[2].str() == "ms" ? v / 1000.0 : v;
}

json settings_sent(json body) {
  for (const char* k : {"model", "messages", "contents", "systemInstruction"}) body.erase(k);
  return body;
}

namespace {

class GeminiWire : public WireFormat {
 public:
  explicit GeminiWire(GeminiOptions o) : opt_(std::move(o)) {}

  std::string path(const std::string& prefix, const std::string& model) const override {
    return prefix + "/v1beta/models/" + model + ":generateContent";
  }

  json body(const StageRequest& req) const override {
    const bool constrained = req.fields.constrained;
    json parts = json::array();
    for (const auto& p : req.parts) {
      if (p.png)
        parts.push_back({{"inlineData", {{"mimeType", "image/png"}, {"data", base64_encode(*p.png)}}}});
      else
        parts.push_back({{"text", p.text}});
    }
    json b;
    b["contents"] = json::array({{{"role", "user"}, {"parts", parts}}});
    if (!req.system.empty()) b["systemInstruction"] = {{"parts", json::array({{{"text", req.system}}})}};
    json gen = {{"temperature", req.temperature}, {"maxOutputTokens", req.max_tokens}};
    if (constrained && req.constraint == Constraint::OneOf) {
      gen["responseMimeType"] = "text/x.enum";
      gen["responseSchema"] = {{"type", "STRING"}, {"enum", req.choices}};
    } else if (constrained && req.constraint == Constraint::ListOf) {
      gen["responseMimeType"] = "application/json";
      gen["responseSchema"] = {{"type", "ARRAY"},
                               {"items", {{"type", "STRING"}, {"enum", req.choices}}},
                               {"minItems", req.list_size},
                               {"maxItems", req.list_size}};
    }
    // Sending both a budget and a level is a 400; the teacher refuses such a setting at start.
    if (req.thinking_budget >= 0) gen["thinkingConfig"] = {{"thinkingBudget", req.thinking_budget}};
    else if (!req.thinking_level.empty()) gen["thinkingConfig"] = {{"thinkingLevel", req.thinking_level}};
    b["generationConfig"] = gen;
    json safety = json::array();
    for (const char* c : {"HARM_CATEGORY_HARASSMENT", "HARM_CATEGORY_HATE_SPEECH",
                          "HARM_CATEGORY_SEXUALLY_EXPLICIT", "HARM_CATEGORY_DANGEROUS_CONTENT"})
      safety.push_back({{"category", c}, {"threshold", opt_.safety_threshold}});
    b["safetySettings"] = safety;
    return b;
  }

  Headers auth(const std::string& key) const override {
    if (key.empty()) return {};
    return {{"x-goog-api-key", key}};
  }

  StageReply parse(int status, const Headers&, const std::string& body) const override {
    StageReply r;
    json j;
    try {
      j = json::parse(body);
    } catch (const json::exception&) {
      if (status == 200) {
        r.failure = Failure::Malformed;
        r.retryable = true;
        r.error = "response is not JSON";
      } else {
        classify_status(status, r);
        r.error = "HTTP " + std::to_string(status);
      }
      return r;
    }
    if (status != 200) return parse_error(status, j);
    if (j.contains("promptFeedback") && j["promptFeedback"].contains("blockReason")) {
      r.failure = Failure::Blocked;
      r.error = "prompt blocked: " + j["promptFeedback"]["blockReason"].dump();
      return r;
    }
    if (j.contains("usageMetadata")) {
      const auto& u = j["usageMetadata"];
      r.input_tokens = token_count(u, "promptTokenCount");
      r.reasoning_tokens = token_count(u, "thoughtsTokenCount");  // not in candidatesTokenCount
      r.output_tokens = token_count(u, "candidatesTokenCount") + r.reasoning_tokens;
    }
    if (!j.contains("candidates") || !j["candidates"].is_array() || j["candidates"].empty()) {
      r.failure = Failure::Empty;
      r.error = "answer has no candidates";
      return r;
    }
    const auto& c = j["candidates"][0];
    std::string finish = c.value("finishReason", "STOP");
    if (c.contains("content") && c["content"].contains("parts") && c["content"]["parts"].is_array()) {
      for (const auto& p : c["content"]["parts"]) {
        if (p.value("thought", false) || !p.contains("text") || !p["text"].is_string()) continue;
        r.text += p["text"].get<std::string>();
      }
    }
    if (finish == "MAX_TOKENS") {
      r.failure = Failure::Truncated;
      r.error = "answer cut off at maxOutputTokens (raise teacher.max_output_tokens)";
    } else if (finish != "STOP") {
      r.failure = Failure::Blocked;
      r.error = "no clean answer: finishReason " + finish;
    } else if (r.text.find_first_not_of(" \t\r\n") == std::string::npos) {
      r.failure = Failure::Empty;
      r.error = "answer has no text";
    }
    return r;
  }

 private:
  static StageReply parse_error(int status, const json& j) {
    StageReply r;
    classify_status(status, r);
    const json& e = j.contains("error") ? j["error"] : j;
    std::string message = e.value("message", std::string());
    std::string st = e.value("status", std::string());
    r.error = "HTTP " + std::to_string(status) + (st.empty() ? "" : " " + st) +
              (message.empty() ? "" : ": " + message.substr(0, 200));
    if (e.contains("details") && e["details"].is_array()) {
      for (const auto& d : e["details"]) {
        std::string type = d.value("@type", std::string());
        if (type.find("RetryInfo") != std::string::npos && d.contains("retryDelay"))
          r.retry_after_s = parse_seconds(d["retryDelay"].get<std::string>());
        if (type.find("QuotaFailure") != std::string::npos && d.contains("violations")) {
          for (const auto& v : d["violations"])
            if (v.value("quotaId", std::string()).find("PerDay") != std::string::npos)
              r.key_exhausted = true;
        }
      }
    }
    if (r.retry_after_s < 0 && status == 429) {
      auto pos = message.find("retry in");
      if (pos != std::string::npos) r.retry_after_s = parse_seconds(message.substr(pos));
    }
    if (r.key_exhausted) r.retryable = true;  // with another key, if any
    return r;
  }

  GeminiOptions opt_;
};

}  // namespace

std::unique_ptr<WireFormat> make_gemini_wire(const GeminiOptions& options) {
  return std::make_unique<GeminiWire>(options);
}

}  // namespace erlvlm::teacher::wire

#include "erlvlm/teacher/prompts.h"

#include <algorithm>
#include <cctype>
#include <nlohmann/json.hpp>

#include "erlvlm/core/error.h"

namespace erlvlm::teacher {

PromptSet default_prompts() {
  PromptSet p;
  // ERL-VLM, MetaWorld (paper table "Prompt Template for ERL-VLM used in MetaWorld").
  p.analysis =
      "You will be presented an image of a robot arm performing the task {task}. Please focus on "
      "the target object in the task and carefully analyze the image in term of completing the "
      "task.";
  p.rating =
      "{analysis}\n\nFrom the above analyses, based on this rating category: [{labels}], how "
      "would you rate this image in terms of completing task {task}?";
  // ERL-VLM, ALFRED (multi-frame segment tiled into one image, actions in text).
  p.segment_analysis =
      "You will be presented with an image containing a segment of the trajectory of a robot "
      "performing the task {task}. The trajectory segment contains {n_frames} time steps of "
      "visual observations, corresponding to {n_transitions} intermediate actions. Each time "
      "step is labelled T0, T1, ... in its top-left corner.\n\n"
      "The intermediate actions are: {actions}.\n\n"
      "Note that when an object is picked up, it appears close to the bottom of the view.\n\n"
      "Please analyze the visual differences between consecutive time steps, reply the changes "
      "between consecutive time steps in each line explicitly. For example:\n"
      "- Timestep 0 to 1 (Executed action): Your analysis\n"
      "- Timestep 1 to 2 (Executed action): Your analysis\n"
      "- and so on\n"
      "The task is to {task}, analyze this segment in terms of completing the task.";
  p.segment_rating =
      "{analysis}\n\nYou are tasked with rating the RL agent's performance in completing a task "
      "{task}. From the above analyses for {n_transitions} transitions, based on this rating "
      "category: [{labels}], where:\n{label_definitions}\n\n"
      "How would you rate each transition in terms of completing task?\n"
      "Please reply a single line of list of ratings for {n_transitions} transitions.\n"
      "(For example: [rating of transition 1, rating of transition 2, ..., rating of transition "
      "{n_transitions}]).";
  // RL-VLM-F, MetaWorld (pairwise preference).
  p.pair_image_1 = "Consider the following two images:\nImage 1:";
  p.pair_image_2 = "Image 2:";
  p.pair_analysis =
      "1. What is shown in Image 1?\n2. What is shown in Image 2?\n3. The goal is to {task}. Is "
      "there any difference between Image 1 and Image 2 in terms of achieving the goal?";
  p.pair_rating =
      "Based on the text below to the questions:\n"
      "1. What is shown in Image 1?\n2. What is shown in Image 2?\n3. The goal is to {task}. Is "
      "there any difference between Image 1 and Image 2 in terms of achieving the goal?\n\n"
      "{analysis}\n\n"
      "Is the goal better achieved in Image 1 or Image 2? Reply a single line of 0 if the goal "
      "is better achieved in Image 1, or 1 if it is better achieved in Image 2. Reply -1 if the "
      "text is unsure or there is no difference.";
  return p;
}

std::vector<std::string> template_placeholders(const std::string& tmpl) {
  std::vector<std::string> out;
  for (size_t i = 0; i < tmpl.size(); ++i) {
    if (tmpl[i] == '{' && i + 1 < tmpl.size() && tmpl[i + 1] == '{') { ++i; continue; }
    if (tmpl[i] != '{') continue;
    size_t end = tmpl.find('}', i);
    if (end == std::string::npos) break;
    out.push_back(tmpl.substr(i + 1, end - i - 1));
    i = end;
  }
  return out;
}

std::string render_template(const std::string& tmpl, const PromptVars& vars,
                            const std::string& origin) {
  std::string out;
  out.reserve(tmpl.size() + 256);
  for (size_t i = 0; i < tmpl.size(); ++i) {
    char c = tmpl[i];
    if ((c == '{' || c == '}') && i + 1 < tmpl.size() && tmpl[i + 1] == c) {
      out += c;
      ++i;
      continue;
    }
    if (c != '{') { out += c; continue; }
    size_t end = tmpl.find('}', i);
    if (end == std::string::npos) throw Error(origin + ": unclosed '{' in prompt template");
    std::string name = tmpl.substr(i + 1, end - i - 1);
    auto it = vars.find(name);
    if (it == vars.end()) {
      std::string known;
      for (const auto& [k, v] : vars) known += (known.empty() ? "" : ", ") + ("{" + k + "}");
      throw Error(origin + ": unknown placeholder {" + name + "} in prompt template (known: " +
                  known + ")");
    }
    out += it->second;
    i = end;
  }
  return out;
}

namespace {

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Drops markdown emphasis, quotes, brackets and trailing punctuation; keeps word characters.
std::string normalise(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '*' || c == '"' || c == '`' || c == '\'' || c == '_' || c == '#') continue;
    out += c;
  }
  size_t b = out.find_first_not_of(" \t\r\n.:;,!-[]()");
  size_t e = out.find_last_not_of(" \t\r\n.:;,!-[]()");
  if (b == std::string::npos) return "";
  return lower(out.substr(b, e - b + 1));
}

bool word_char(char c) { return std::isalnum(static_cast<unsigned char>(c)) != 0; }

// Every label occurring as whole words in `text` (lower case), longest labels first so that
// "very good" is not also counted as "good". Returns label indices in order of appearance.
std::vector<int> find_labels(std::string text, const std::vector<std::string>& labels) {
  std::vector<int> order(labels.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return labels[a].size() > labels[b].size(); });
  std::vector<std::pair<size_t, int>> hits;
  for (int li : order) {
    std::string l = lower(labels[li]);
    if (l.empty()) continue;
    size_t pos = 0;
    while ((pos = text.find(l, pos)) != std::string::npos) {
      size_t end = pos + l.size();
      bool left = pos == 0 || !word_char(text[pos - 1]);
      bool right = end >= text.size() || !word_char(text[end]);
      if (left && right) {
        hits.emplace_back(pos, li);
        std::fill(text.begin() + pos, text.begin() + end, '\x01');  // mask it
      }
      pos = end;
    }
  }
  std::sort(hits.begin(), hits.end());
  std::vector<int> out;
  for (const auto& h : hits) out.push_back(h.second);
  return out;
}

std::optional<int> exact_label(const std::string& text, const std::vector<std::string>& labels) {
  std::string n = normalise(text);
  for (size_t i = 0; i < labels.size(); ++i)
    if (n == lower(labels[i])) return static_cast<int>(i);
  return std::nullopt;
}

std::string clip(const std::string& s) {
  std::string one;
  for (char c : s) one += (c == '\n' || c == '\r') ? ' ' : c;
  return one.size() > 80 ? one.substr(0, 77) + "..." : one;
}

}  // namespace

LabelParse parse_label(const std::string& text, const std::vector<std::string>& labels) {
  LabelParse r;
  // JSON answers from constrained decoding: "Good", {"rating": "Good"}, ["Good"].
  try {
    auto j = nlohmann::json::parse(text);
    if (j.is_object() && j.contains("rating")) j = j["rating"];
    if (j.is_array() && j.size() == 1) j = j[0];
    if (j.is_string()) {
      if (auto e = exact_label(j.get<std::string>(), labels)) return {{*e}, ""};
    }
  } catch (const nlohmann::json::exception&) {
  }
  if (auto e = exact_label(text, labels)) return {{*e}, ""};
  std::string low = lower(text);
  // An explicit "rating: X" line decides; the last one wins (models restate the question first).
  size_t pos = low.rfind("rating");
  while (pos != std::string::npos) {
    size_t colon = low.find_first_of(":\n", pos);
    if (colon != std::string::npos && low[colon] == ':') {
      size_t eol = low.find('\n', colon);
      auto found = find_labels(low.substr(colon + 1, eol == std::string::npos ? std::string::npos
                                                                              : eol - colon - 1),
                               labels);
      if (!found.empty() &&
          std::all_of(found.begin(), found.end(), [&](int x) { return x == found[0]; }))
        return {{found[0]}, ""};
    }
    if (pos == 0) break;
    pos = low.rfind("rating", pos - 1);
  }
  auto found = find_labels(low, labels);
  if (found.empty()) {
    r.error = "answer names no label of the scale: '" + clip(text) + "'";
    return r;
  }
  if (!std::all_of(found.begin(), found.end(), [&](int x) { return x == found[0]; })) {
    r.error = "answer names several labels: '" + clip(text) + "'";
    return r;
  }
  return {{found[0]}, ""};
}

LabelParse parse_label_list(const std::string& text, const std::vector<std::string>& labels,
                            int count) {
  LabelParse r;
  std::vector<std::string> items;
  try {
    auto j = nlohmann::json::parse(text);
    if (j.is_object() && j.contains("ratings")) j = j["ratings"];
    if (j.is_array()) {
      for (const auto& x : j) items.push_back(x.is_string() ? x.get<std::string>() : x.dump());
    }
  } catch (const nlohmann::json::exception&) {
  }
  if (items.empty()) {
    // The last [...] in the text, split at commas; otherwise every label in reading order.
    size_t close = text.rfind(']');
    size_t open = close == std::string::npos ? std::string::npos : text.rfind('[', close);
    if (open != std::string::npos) {
      std::string inner = text.substr(open + 1, close - open - 1);
      size_t start = 0;
      while (start <= inner.size()) {
        size_t comma = inner.find(',', start);
        if (comma == std::string::npos) comma = inner.size();
        items.push_back(inner.substr(start, comma - start));
        start = comma + 1;
      }
    }
  }
  if (!items.empty()) {
    for (const auto& it : items) {
      auto one = parse_label(it, labels);
      if (!one.ok()) {
        r.ratings.clear();
        r.error = "list item: " + one.error;
        return r;
      }
      r.ratings.push_back(one.ratings[0]);
    }
  } else {
    r.ratings = find_labels(lower(text), labels);
  }
  if (static_cast<int>(r.ratings.size()) != count) {
    r.error = "expected " + std::to_string(count) + " ratings, got " +
              std::to_string(r.ratings.size()) + ": '" + clip(text) + "'";
    r.ratings.clear();
  }
  return r;
}

std::optional<int> parse_preference(const std::string& text) {
  size_t start = 0;
  while (start < text.size()) {
    size_t eol = text.find('\n', start);
    if (eol == std::string::npos) eol = text.size();
    std::string line = text.substr(start, eol - start);
    for (size_t i = 0; i < line.size(); ++i) {
      bool neg = line[i] == '-' && i + 1 < line.size() && line[i + 1] == '1';
      size_t d = neg ? i + 1 : i;
      if (!std::isdigit(static_cast<unsigned char>(line[d]))) continue;
      if (d > 0 && !neg && word_char(line[d - 1])) continue;
      size_t e = d;
      while (e < line.size() && std::isdigit(static_cast<unsigned char>(line[e]))) ++e;
      if (e < line.size() && (word_char(line[e]) || line[e] == '.')) {
        if (!(line[e] == '.' && (e + 1 == line.size() || !word_char(line[e + 1])))) {
          i = e;
          continue;
        }
      }
      std::string num = line.substr(d, e - d);
      if (neg && num == "1") return -1;
      if (!neg && (num == "0" || num == "1")) return std::stoi(num);
      return std::nullopt;  // the first number is not an answer
    }
    start = eol + 1;
  }
  return std::nullopt;
}

}  // namespace erlvlm::teacher

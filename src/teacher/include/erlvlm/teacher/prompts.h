#pragma once
// Prompt templates and answer parsing. Templates are plain text with {placeholders}:
//   {task}               the task description
//   {labels}             the rating labels joined with ", " (e.g. "Bad, Average, Good")
//   {label_definitions}  one "- Label: definition" line per label (teacher.label_definitions)
//   {analysis}           the text of the analysis stage (rating templates only)
//   {n_frames} {n_transitions}  size of a multi-frame segment
//   {actions}            the segment's action names joined with ", "
//   {actions_1} {actions_2} {n_frames_1} ... the same for the two segments of a pairwise query
// The built-in defaults are the paper's (appendix C); configs/teachers/*.yaml carry them too.
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace erlvlm::teacher {

struct PromptSet {
  std::string system;            // optional system instruction ("" = none)
  std::string analysis;          // single image (MetaWorld template)
  std::string rating;
  std::string segment_analysis;  // multi-frame segment tiled into one image (ALFRED template)
  std::string segment_rating;
  std::string pair_image_1;      // RL-VLM-F preference: text before image 1,
  std::string pair_image_2;      // before image 2,
  std::string pair_analysis;     // and after both
  std::string pair_rating;
};
PromptSet default_prompts();

using PromptVars = std::map<std::string, std::string>;
// Replaces every {name}; an unknown placeholder throws Error naming it and `origin` (the config
// key). "{{" and "}}" give literal braces.
std::string render_template(const std::string& tmpl, const PromptVars& vars,
                            const std::string& origin);
// Placeholders used by a template (for validation before any work starts).
std::vector<std::string> template_placeholders(const std::string& tmpl);

// Parsing of answer text. A result is either an index into the labels or an error text.
struct LabelParse {
  std::vector<int> ratings;  // one (parse_label) or `count` (parse_label_list); empty on failure
  std::string error;         // why it could not be read
  bool ok() const { return !ratings.empty(); }
};
// Reads one label from "Good", "good.", "**Good**", "Rating: Good", {"rating": "Good"},
// "\"Good\"" ... Longer labels win over their parts ("Very Good" is not "Good"). Text naming two
// different labels without a "Rating:" line is ambiguous, and a failure.
LabelParse parse_label(const std::string& text, const std::vector<std::string>& labels);
// Reads `count` labels from "[Bad, Average, Good]", a JSON array, {"ratings": [...]}, or one per
// line ("1. Bad"); the count must match.
LabelParse parse_label_list(const std::string& text, const std::vector<std::string>& labels,
                            int count);
// RL-VLM-F's answer: 0, 1 or -1 (unsure) on the first line that holds a number.
std::optional<int> parse_preference(const std::string& text);

}  // namespace erlvlm::teacher

#pragma once
// Drawing with gnuplot without letting data become code. Run directories travel between users,
// so labels, run names and paths from them must reach gnuplot as inert text: gnuplot runs
// backticks inside double-quoted strings, a file name starting with '<' or '|' is a shell
// command, and a shell between us and gnuplot would add its own metacharacters.
#include <string>

namespace erlvlm {

// `text` as a gnuplot single-quoted string, the one form gnuplot never interprets (no backtick,
// macro or escape processing): quotes doubled, control characters (a line break would end the
// command) replaced by spaces.
std::string gnuplot_text(const std::string& text);

// Runs `gnuplot SCRIPT` in `dir` without a shell, its output in dir/gnuplot.log. The script
// names its files relative to `dir`, so no path from outside reaches it. Throws Error with the
// log's first line when gnuplot fails, or saying how to install it when it is missing.
void run_gnuplot(const std::string& dir, const std::string& script);

}  // namespace erlvlm

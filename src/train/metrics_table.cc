#include "erlvlm/train/metrics_table.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace erlvlm::train {

std::string csv_number(double v) {
  if (std::isnan(v)) return std::string();
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return std::string(b);
}

double last_number_in_column(const std::string& file, const std::string& column) {
  std::ifstream in(file);
  std::string line;
  if (!std::getline(in, line)) return NAN;
  std::vector<std::string> names;
  std::stringstream header(line);
  for (std::string c; std::getline(header, c, ',');) names.push_back(c);
  const auto found = std::find(names.begin(), names.end(), column);
  if (found == names.end()) return NAN;
  const auto col = found - names.begin();
  double last = NAN;
  while (std::getline(in, line)) {
    std::stringstream row(line);
    std::string cell;
    std::ptrdiff_t i = 0;
    for (; i <= col && std::getline(row, cell, ','); ++i) {
    }
    if (i == col + 1 && !cell.empty()) last = std::strtod(cell.c_str(), nullptr);
  }
  return last;
}

}  // namespace erlvlm::train

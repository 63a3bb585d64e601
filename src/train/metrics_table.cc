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

std::vector<std::vector<double>> numbers_in_columns(const std::string& file, const std::vector<std::string>& columns) {
  const auto cells_of = [](const std::string& line) {
    std::vector<std::string> cells;
    std::stringstream s(line);
    for (std::string c; std::getline(s, c, ',');) cells.push_back(c);
    return cells;
  };
  std::vector<std::vector<double>> rows;
  std::ifstream in(file);
  std::string line;
  if (!std::getline(in, line)) return rows;
  const auto names = cells_of(line);
  std::vector<size_t> at;
  for (const auto& c : columns) at.push_back(static_cast<size_t>(std::find(names.begin(), names.end(), c) - names.begin()));
  while (std::getline(in, line)) {
    const auto cells = cells_of(line);
    std::vector<double> row;
    for (const size_t i : at) {
      char* end = nullptr;
      const double v = i < cells.size() && !cells[i].empty() ? std::strtod(cells[i].c_str(), &end) : NAN;
      row.push_back(end && *end == '\0' ? v : NAN);
    }
    rows.push_back(std::move(row));
  }
  return rows;
}

double last_number_in_column(const std::string& file, const std::string& column) {
  const auto rows = numbers_in_columns(file, {column});
  for (auto r = rows.rbegin(); r != rows.rend(); ++r)
    if (!std::isnan((*r)[0])) return (*r)[0];
  return NAN;
}

}  // namespace erlvlm::train

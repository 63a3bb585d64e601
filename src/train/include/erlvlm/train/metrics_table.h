#pragma once
// A CSV table whose header and rows come from one column list (metrics.csv, sessions.csv):
// columns are only ever added at the end, so a resume can upgrade an older file's header.
#include <functional>
#include <string>
#include <vector>

namespace erlvlm::train {

// A CSV cell: 6 significant digits, empty for NaN.
std::string csv_number(double v);

template <typename Row>
struct Column {
  std::string name;
  std::function<std::string(const Row&)> cell;
};

template <typename Row>
std::string csv_header(const std::vector<Column<Row>>& columns) {
  std::string line;
  for (const auto& c : columns) line += (line.empty() ? "" : ",") + c.name;
  return line + "\n";
}

template <typename Row>
std::string csv_row(const std::vector<Column<Row>>& columns, const Row& row) {
  std::string line;
  for (const auto& c : columns) line += (line.empty() ? "" : ",") + c.cell(row);
  return line + "\n";
}

// The rows of a CSV file with a header, as the numbers in `columns` (NaN for a missing column
// or an empty or non-numeric cell); none when the file is missing.
std::vector<std::vector<double>> numbers_in_columns(const std::string& file, const std::vector<std::string>& columns);
// The last non-empty number in `column` of a CSV file with a header; NaN when the file, the
// column or a value is missing.
double last_number_in_column(const std::string& file, const std::string& column);

}  // namespace erlvlm::train

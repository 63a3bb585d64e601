// The synthetic teacher: the true class from ground truth, then a seeded noise model.
#include <algorithm>
#include <cmath>
#include <mutex>
#include <random>

#include "erlvlm/core/error.h"
#include "internal.h"

namespace erlvlm::teacher {

namespace {

class SyntheticTeacher : public Teacher {
 public:
  explicit SyntheticTeacher(const Config& c) : rng_(static_cast<uint64_t>(c.get_int("teacher.seed"))) {
    labels_ = resolve_labels(c);
    task_ = c.get_string("task_description");
    const int n = num_ratings();
    from_return_ = c.get_string("teacher.label_from") == "return";
    thresholds_ = c.get_double_list("teacher.thresholds");
    if (thresholds_.empty()) {
      for (int i = 1; i < n; ++i) thresholds_.push_back(static_cast<double>(i) / n);
    }
    if (static_cast<int>(thresholds_.size()) != n - 1 ||
        !std::is_sorted(thresholds_.begin(), thresholds_.end()))
      throw Error("teacher.thresholds needs " + std::to_string(n - 1) +
                  " increasing values for num_ratings=" + std::to_string(n));
    return_range_ = c.get_double_list("teacher.return_range");
    if (!return_range_.empty() && (return_range_.size() != 2 || return_range_[1] <= return_range_[0]))
      throw Error("teacher.return_range must be [min, max] with min < max");
    auto conf = c.get_double_list("teacher.confusion");
    if (!conf.empty()) {
      if (static_cast<int>(conf.size()) != n * n)
        throw Error("teacher.confusion needs " + std::to_string(n * n) + " values (n*n, row = true class), got " +
                    std::to_string(conf.size()));
      for (int r = 0; r < n; ++r) {
        std::vector<double> row(conf.begin() + r * n, conf.begin() + (r + 1) * n);
        for (double v : row)
          if (v < 0) throw Error("teacher.confusion has a negative entry");
        double sum = 0;
        for (double v : row) sum += v;
        if (std::abs(sum - 1.0) > 1e-6)
          throw Error("teacher.confusion row " + std::to_string(r) + " sums to " + std::to_string(sum) +
                      ", not 1");
        rows_.emplace_back(row.begin(), row.end());
      }
    } else {
      double a = c.get_double("teacher.accuracy");
      if (a < 0 || a > 1) throw Error("teacher.accuracy must be in [0, 1], got " + std::to_string(a));
      for (int r = 0; r < n; ++r) {
        std::vector<double> row(n, (1.0 - a) / (n - 1));
        row[r] = a;
        rows_.emplace_back(row.begin(), row.end());
      }
    }
  }

  std::string name() const override {
    return std::string("synthetic:") + (from_return_ ? "return" : "progress");
  }

  TeacherStats stats() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
  }

  std::vector<RatingAnswer> rate(const std::vector<Segment>& segments) override {
    std::vector<RatingAnswer> out(segments.size());
    // Return bins: the configured range, else the batch's own range (RbRL's equal-width bins).
    double lo = 0, hi = 0;
    if (from_return_) {
      if (!return_range_.empty()) {
        lo = return_range_[0];
        hi = return_range_[1];
      } else {
        bool first = true;
        for (const auto& s : segments) {
          if (!s.env_return) continue;
          lo = first ? *s.env_return : std::min(lo, *s.env_return);
          hi = first ? *s.env_return : std::max(hi, *s.env_return);
          first = false;
        }
      }
    }
    std::lock_guard<std::mutex> lock(mutex_);
    for (size_t i = 0; i < segments.size(); ++i) {
      const auto& s = segments[i];
      auto& a = out[i];
      ++stats_.queries;
      if (from_return_) {
        if (!s.env_return) {
          fail(a, "segment has no env return (teacher.label_from=return)");
          continue;
        }
        int n = num_ratings();
        double x = hi > lo ? (*s.env_return - lo) / (hi - lo) : 1.0;
        int cls = std::clamp(static_cast<int>(std::floor(x * n)), 0, n - 1);
        set(a, {noisy(cls)});
        continue;
      }
      if (s.progress.empty() && s.success.empty()) {
        fail(a, "segment has no ground truth (progress/success) for the synthetic teacher");
        continue;
      }
      // One frame: that frame. Several: one rating per transition, of the frame it reaches.
      size_t frames = std::max(s.progress.size(), s.success.size());
      std::vector<int> ratings;
      for (size_t f = frames > 1 ? 1 : 0; f < frames; ++f) ratings.push_back(noisy(true_class(s, f)));
      set(a, ratings);
    }
    return out;
  }

  std::vector<PreferenceAnswer> compare(const std::vector<Segment>& first,
                                        const std::vector<Segment>& second) override {
    if (first.size() != second.size()) throw Error("compare: the two segment lists differ in size");
    std::vector<PreferenceAnswer> out(first.size());
    std::lock_guard<std::mutex> lock(mutex_);
    for (size_t i = 0; i < first.size(); ++i) {
      ++stats_.queries;
      auto score = [&](const Segment& s) -> std::optional<double> {
        if (from_return_) return s.env_return;
        if (!s.success.empty() && s.success.back()) return 2.0;
        if (!s.progress.empty()) return s.progress.back();
        return std::nullopt;
      };
      auto a = score(first[i]), b = score(second[i]);
      if (!a || !b) {
        out[i].failure = Failure::NoGroundTruth;
        out[i].error = "segment has no ground truth for the synthetic teacher";
        ++stats_.failures[failure_name(out[i].failure)];
        continue;
      }
      int truth = *a == *b ? -1 : (*a > *b ? 0 : 1);
      // With probability 1 - accuracy of the true class's row the answer flips (unsure stays).
      double acc = rows_[num_ratings() - 1][num_ratings() - 1];
      if (truth >= 0 && std::uniform_real_distribution<double>(0, 1)(rng_) >= acc) truth = 1 - truth;
      out[i].preference = truth;
    }
    return out;
  }

 private:
  int true_class(const Segment& s, size_t f) const {
    const int n = num_ratings();
    if (f < s.success.size() && s.success[f]) return n - 1;
    if (f >= s.progress.size()) return 0;
    int cls = 0;
    while (cls < n - 1 && s.progress[f] >= thresholds_[cls]) ++cls;
    return cls;
  }

  int noisy(int cls) {
    return std::discrete_distribution<int>(rows_[cls].begin(), rows_[cls].end())(rng_);
  }

  void set(RatingAnswer& a, const std::vector<int>& ratings) {
    a.rating = ratings.back();
    if (ratings.size() > 1) a.transition_ratings = ratings;
    a.label = labels_[*a.rating];
  }

  void fail(RatingAnswer& a, const std::string& why) {
    a.failure = Failure::NoGroundTruth;
    a.error = why;
    ++stats_.failures[failure_name(a.failure)];
  }

  std::mt19937_64 rng_;
  bool from_return_ = false;
  std::vector<double> thresholds_, return_range_;
  std::vector<std::vector<double>> rows_;
  mutable std::mutex mutex_;
  TeacherStats stats_;
};

}  // namespace

std::unique_ptr<Teacher> make_synthetic_teacher(const Config& config) {
  return std::make_unique<SyntheticTeacher>(config);
}

}  // namespace erlvlm::teacher

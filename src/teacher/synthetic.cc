// The synthetic teacher: the true class from ground truth, perceived through an image-seeded
// error model (docs/TEACHERS.md, "Synthetic teacher").
#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <random>
#include <thread>

#include "erlvlm/core/error.h"
#include "internal.h"

namespace erlvlm::teacher {

namespace {

uint64_t mix64(uint64_t x) {  // splitmix64's finaliser: a well-spread 64-bit hash step
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

uint64_t fnv1a(const void* data, size_t n, uint64_t h = 0xcbf29ce484222325ULL) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ULL;
  return h;
}

// A standard normal draw that is a pure function of `key` (Box-Muller on two hashed uniforms).
double normal_of(uint64_t key) {
  const uint64_t a = mix64(key), b = mix64(a);
  const double u1 = (static_cast<double>(a >> 11) + 0.5) / 9007199254740992.0;
  const double u2 = static_cast<double>(b >> 11) / 9007199254740992.0;
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}

// What identifies frame f of a segment to the error model: its pixels, or without pixels its
// ground truth, so that identical images (or identical ground truth) are perceived alike.
uint64_t frame_key(const Segment& s, size_t f) {
  if (f < s.frames.size() && !s.frames[f].empty()) {
    const Image& im = s.frames[f];
    const int32_t dims[2] = {im.width, im.height};
    return fnv1a(im.pixels.data(), im.pixels.size(), fnv1a(dims, sizeof dims));
  }
  const double p = f < s.progress.size() ? s.progress[f] : -1.0;
  const uint8_t ok = f < s.success.size() && s.success[f];
  return fnv1a(&ok, 1, fnv1a(&p, sizeof p)) ^ 0x5bd1e995ULL;
}

class SyntheticTeacher : public Teacher {
 public:
  explicit SyntheticTeacher(const Config& c)
      : seed_(static_cast<uint64_t>(c.get_int("teacher.seed"))),
        trial_(static_cast<uint64_t>(c.get_int("teacher.trial"))),
        rng_(seed_) {
    labels_ = resolve_labels(c);
    task_ = c.get_string("task_description");
    const int n = num_ratings();
    from_return_ = c.get_string("teacher.label_from") == "return";
    read_thresholds(c, n);
    return_range_ = c.get_double_list("teacher.return_range");
    if (!return_range_.empty() && (return_range_.size() != 2 || return_range_[1] <= return_range_[0]))
      throw Error("teacher.return_range must be [min, max] with min < max");
    noise_ = c.get_double("teacher.noise");
    margin_ = c.get_double("teacher.success_margin");
    consistency_ = c.get_double("teacher.consistency");
    if (!(noise_ >= 0)) throw Error("teacher.noise must be >= 0, got " + format_number(noise_));
    if (!(margin_ > 0)) throw Error("teacher.success_margin must be > 0, got " + format_number(margin_));
    if (!(consistency_ >= 0 && consistency_ <= 1))
      throw Error("teacher.consistency must be in [0, 1], got " + format_number(consistency_));
    if (from_return_ && noise_ > 0)
      throw Error("teacher.noise applies to teacher.label_from=progress only (return bins are RbRL's "
                  "ground truth; give teacher.accuracy for noisy bins)");
    read_legacy_noise(c, n);
    latency_s_ = c.get_double("teacher.latency_s");
    concurrency_ = std::max<int64_t>(1, c.get_int("teacher.concurrency"));
    if (!(latency_s_ >= 0)) throw Error("teacher.latency_s must be >= 0, got " + format_number(latency_s_));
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
    const uint64_t trial = trial_++;
    const int n = num_ratings();
    for (size_t i = 0; i < segments.size(); ++i) {
      const auto& s = segments[i];
      auto& a = out[i];
      ++stats_.queries;
      if (from_return_) {
        if (!s.env_return) {
          fail(a, "segment has no env return (teacher.label_from=return)");
          continue;
        }
        const double x = hi > lo ? (*s.env_return - lo) / (hi - lo) : 1.0;
        const int cls = std::clamp(static_cast<int>(std::floor(x * n)), 0, n - 1);
        set(a, {legacy_ ? legacy_noisy(cls) : cls});
        continue;
      }
      if (s.progress.empty() && s.success.empty()) {
        fail(a, "segment has no ground truth (progress/success) for the synthetic teacher");
        continue;
      }
      // One frame: that frame. Several: one rating per transition, of the frame it reaches.
      const size_t frames = std::max(s.progress.size(), s.success.size());
      std::vector<int> ratings;
      for (size_t f = frames > 1 ? 1 : 0; f < frames; ++f)
        ratings.push_back(legacy_ ? legacy_noisy(class_of(position(s, f))) : class_of(perceived(s, f, trial)));
      set(a, ratings);
    }
    if (progress_ && !segments.empty()) progress_(segments.size(), segments.size());
    wait_as_a_vlm(segments.size());
    return out;
  }

  std::vector<PreferenceAnswer> compare(const std::vector<Segment>& first,
                                        const std::vector<Segment>& second) override {
    if (first.size() != second.size()) throw Error("compare: the two segment lists differ in size");
    std::vector<PreferenceAnswer> out(first.size());
    std::lock_guard<std::mutex> lock(mutex_);
    const uint64_t trial = trial_++;
    for (size_t i = 0; i < first.size(); ++i) {
      ++stats_.queries;
      // The last frames' perceived positions, as in rate(): a VLM that misjudges a frame when
      // rating it misjudges it the same way when comparing.
      auto score = [&](const Segment& s) -> std::optional<double> {
        if (from_return_) return s.env_return;
        const size_t frames = std::max(s.progress.size(), s.success.size());
        if (frames == 0) return std::nullopt;
        return legacy_ ? position(s, frames - 1) : perceived(s, frames - 1, trial);
      };
      auto a = score(first[i]), b = score(second[i]);
      if (!a || !b) {
        out[i].failure = Failure::NoGroundTruth;
        out[i].error = "segment has no ground truth for the synthetic teacher";
        ++stats_.failures[failure_name(out[i].failure)];
        continue;
      }
      int truth = *a == *b ? -1 : (*a > *b ? 0 : 1);
      if (legacy_) {  // teacher.accuracy: flips with probability 1 - the top row's accuracy
        const double acc = rows_[num_ratings() - 1][num_ratings() - 1];
        if (truth >= 0 && std::uniform_real_distribution<double>(0, 1)(rng_) >= acc) truth = 1 - truth;
      }
      out[i].preference = truth;
    }
    wait_as_a_vlm(first.size());
    return out;
  }

 private:
  // teacher.latency_s: the time a VLM would take for `queries`, concurrency at a time.
  void wait_as_a_vlm(size_t queries) const {
    if (latency_s_ <= 0 || queries == 0) return;
    const auto rounds = (static_cast<int64_t>(queries) + concurrency_ - 1) / concurrency_;
    std::this_thread::sleep_for(std::chrono::duration<double>(latency_s_ * static_cast<double>(rounds)));
  }

  void read_thresholds(const Config& c, int n) {
    // n-2 cut points split the unsolved frames into the classes below the top; a list of n-1
    // (the form before the top class meant success) is read as its first n-2.
    thresholds_ = c.get_double_list("teacher.thresholds");
    if (thresholds_.empty()) {
      for (int i = 1; i < n - 1; ++i) thresholds_.push_back(static_cast<double>(i) / (n - 1));
    } else if (static_cast<int>(thresholds_.size()) == n - 1) {
      thresholds_.pop_back();
    }
    if (static_cast<int>(thresholds_.size()) != n - 2 || !std::is_sorted(thresholds_.begin(), thresholds_.end()))
      throw Error("teacher.thresholds needs " + std::to_string(n - 2) +
                  " increasing progress cut points (the classes below the top; the top class is "
                  "success) for num_ratings=" + std::to_string(n) + ", got " +
                  std::to_string(thresholds_.size()));
  }

  void read_legacy_noise(const Config& c, int n) {
    auto conf = c.get_double_list("teacher.confusion");
    const double a = c.get_double("teacher.accuracy");
    if (a < 0 || a > 1) throw Error("teacher.accuracy must be in [0, 1], got " + format_number(a));
    legacy_ = !conf.empty() || a < 1;
    if (legacy_ && noise_ > 0)
      throw Error("teacher.noise and teacher.accuracy/teacher.confusion are two noise models: give "
                  "one (teacher.noise is the image-dependent one; docs/TEACHERS.md)");
    if (!conf.empty()) {
      if (static_cast<int>(conf.size()) != n * n)
        throw Error("teacher.confusion needs " + std::to_string(n * n) + " values (n*n, row = true class), got " +
                    std::to_string(conf.size()));
      for (int r = 0; r < n; ++r) {
        std::vector<double> row(conf.begin() + r * n, conf.begin() + (r + 1) * n);
        double sum = 0;
        for (double v : row) {
          if (v < 0) throw Error("teacher.confusion has a negative entry");
          sum += v;
        }
        if (std::abs(sum - 1.0) > 1e-6)
          throw Error("teacher.confusion row " + std::to_string(r) + " sums to " + std::to_string(sum) +
                      ", not 1");
        rows_.push_back(row);
      }
    } else {
      for (int r = 0; r < n; ++r) {
        std::vector<double> row(n, (1.0 - a) / (n - 1));
        row[r] = a;
        rows_.push_back(row);
      }
    }
  }

  // Where frame f sits on the perception axis: its progress when unsolved (the lower classes'
  // cut points lie in [0, 1)), 1 + success_margin when solved; the top class lies above 1, so an
// unsolved frame is never in it unless misperceived.
  double position(const Segment& s, size_t f) const {
    if (f < s.success.size() && s.success[f]) return 1.0 + margin_;
    return f < s.progress.size() ? std::min(s.progress[f], 1.0) : 0.0;
  }

  // The standard-normal error with which this teacher sees an image in call `trial`: a share
  // `consistency` of its variance is fixed per image (and seed), the rest is drawn anew per call.
  double perception_error(uint64_t key, uint64_t trial) const {
    const uint64_t fixed = mix64(key ^ mix64(seed_));
    const double u = normal_of(fixed);
    if (consistency_ >= 1) return u;
    return std::sqrt(consistency_) * u + std::sqrt(1 - consistency_) * normal_of(fixed ^ mix64(trial + 1));
  }

  double perceived(const Segment& s, size_t f, uint64_t trial) const {
    const double x = position(s, f);
    return noise_ > 0 ? x + noise_ * perception_error(frame_key(s, f), trial) : x;
  }

  int class_of(double x) const {
    const int n = num_ratings();
    if (x > 1.0) return n - 1;
    int cls = 0;
    while (cls < n - 2 && x >= thresholds_[cls]) ++cls;
    return cls;
  }

  int legacy_noisy(int cls) { return std::discrete_distribution<int>(rows_[cls].begin(), rows_[cls].end())(rng_); }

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

  uint64_t seed_, trial_;
  std::mt19937_64 rng_;  // the legacy per-query model only
  bool from_return_ = false, legacy_ = false;
  double noise_ = 0, margin_ = 0.5, consistency_ = 1;
  double latency_s_ = 0;
  int64_t concurrency_ = 1;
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

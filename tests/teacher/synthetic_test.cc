// The synthetic teacher's error model: the top class is success, errors are a function of the
// image (and seed), they gather near class boundaries, preferences see what ratings see, old
// configs still work, and the presets in configs/teachers reproduce the paper's accuracies on
// each task's scripted expert.
#include <algorithm>
#include <cmath>
#include <filesystem>

#include "erlvlm/core/error.h"
#include "erlvlm/env/env.h"
#include "erlvlm/env/rollout.h"
#include "erlvlm/teacher/consistency.h"
#include "helpers.h"

namespace erlvlm::teacher {
namespace {

using namespace testing;

Config synthetic(std::vector<std::string> extra, std::vector<std::string> files = {}) {
  extra.insert(extra.begin(), "teacher.kind=synthetic");
  return Config::resolve(teacher_config_schema(), files, extra);
}

// Image number `image`: distinct numbers give distinct pixels.
Image numbered(int image) {
  Image im(4, 2);
  for (int b = 0; b < 4; ++b) im.pixels[b] = static_cast<uint8_t>(image >> (8 * b));
  return im;
}

Segment frame(int image, double progress, bool success) {
  Segment s;
  s.frames = {numbered(image)};
  s.progress = {progress};
  s.success = {success};
  return s;
}

std::vector<int> ratings(Teacher& t, const std::vector<Segment>& segs) {
  std::vector<int> r;
  for (const auto& a : t.rate(segs)) r.push_back(a.ok() ? *a.rating : -1);
  return r;
}

TEST(SyntheticTeacher, TheTopClassMeansSuccess) {
  auto t = make_teacher(synthetic({}));
  // However high its progress, an unsolved state is not Good; a solved one is, whatever its progress.
  EXPECT_EQ(ratings(*t, {frame(1, 0.99, false), frame(2, 1.0, false), frame(3, 0.2, true)}),
            (std::vector<int>{1, 1, 2}));
  EXPECT_EQ(ratings(*t, {frame(4, 0.49, false), frame(5, 0.0, false)}), (std::vector<int>{0, 0}));
  auto two = make_teacher(synthetic({"num_ratings=2"}));
  EXPECT_EQ(ratings(*two, {frame(1, 1.0, false), frame(2, 0.0, true)}), (std::vector<int>{0, 1}));
  auto cut = make_teacher(synthetic({"teacher.thresholds=[0.1]"}));
  EXPECT_EQ(ratings(*cut, {frame(1, 0.05, false), frame(2, 0.1, false)}), (std::vector<int>{0, 1}));
}

TEST(SyntheticTeacher, IdenticalFramesGetIdenticalAnswersAndSeedsDiffer) {
  // Frames straddling the Average line, where the error model changes answers most.
  std::vector<Segment> segs;
  for (int i = 0; i < 200; ++i) segs.push_back(frame(i, 0.45 + 0.1 * (i % 10) / 10, false));
  std::vector<Segment> twice = segs;
  twice.insert(twice.end(), segs.begin(), segs.end());
  auto a = make_teacher(synthetic({"teacher.noise=0.2", "teacher.seed=4"}));
  auto b = make_teacher(synthetic({"teacher.noise=0.2", "teacher.seed=4"}));
  auto c = make_teacher(synthetic({"teacher.noise=0.2", "teacher.seed=5"}));
  const auto ra = ratings(*a, twice), rb = ratings(*b, twice), rc = ratings(*c, twice);
  int differ = 0;
  for (size_t i = 0; i < segs.size(); ++i) {
    EXPECT_EQ(ra[i], ra[i + segs.size()]) << i;  // the same image in one call
    EXPECT_EQ(ra[i], rb[i]) << i;                // the same seed
    differ += ra[i] != rc[i];
  }
  EXPECT_GT(differ, 20);
  // Without pixels the ground truth identifies the frame.
  Segment bare;
  bare.progress = {0.5};
  bare.success = {false};
  auto r = ratings(*a, std::vector<Segment>(30, bare));
  EXPECT_EQ(std::count(r.begin(), r.end(), r[0]), 30);
}

TEST(SyntheticTeacher, CallsDifferByTheirVaryingShareOnly) {
  std::vector<Segment> segs;
  for (int i = 0; i < 300; ++i) segs.push_back(frame(i, 0.5, false));
  auto changes = [&](double consistency) {
    auto t = make_teacher(synthetic({"teacher.noise=0.3", "teacher.consistency=" + std::to_string(consistency)}));
    const auto first = ratings(*t, segs), second = ratings(*t, segs);
    int n = 0;
    for (size_t i = 0; i < segs.size(); ++i) n += first[i] != second[i];
    return n;
  };
  EXPECT_EQ(changes(1.0), 0);
  EXPECT_GT(changes(0.5), 30);
  // teacher.trial names the call: a teacher started at trial 1 answers as the first one's second call.
  auto t0 = make_teacher(synthetic({"teacher.noise=0.3"})), t1 = make_teacher(synthetic({"teacher.noise=0.3", "teacher.trial=1"}));
  ratings(*t0, segs);
  EXPECT_EQ(ratings(*t0, segs), ratings(*t1, segs));
}

TEST(SyntheticTeacher, ErrorsGatherNearClassBoundaries) {
  // n = 3, Average from progress 0.5, Good at success: progress 0.25 is far from every line,
  // 0.5 lies on one.
  auto t = make_teacher(synthetic({"teacher.noise=0.1", "teacher.seed=2"}));
  auto wrong = [&](double progress, int truth) {
    std::vector<Segment> segs;
    for (int i = 0; i < 2000; ++i) segs.push_back(frame(i, progress, false));
    const auto r = ratings(*t, segs);
    return static_cast<double>(std::count_if(r.begin(), r.end(), [&](int x) { return x != truth; })) / r.size();
  };
  const double far = wrong(0.25, 0), near = wrong(0.49, 0);
  EXPECT_LT(far, 0.03);
  EXPECT_GT(near, 0.3);
  // Unsolved frames close to completion are taken for success far more often than early ones.
  EXPECT_GT(wrong(0.95, 1), 0.2);
  EXPECT_LT(wrong(0.75, 1), 0.03);  // 0.25 from both lines
}

TEST(SyntheticTeacher, PreferencesFollowThePerceivedProgress) {
  // A pair the teacher rates in different classes is compared the same way.
  auto t = make_teacher(synthetic({"teacher.noise=0.3", "teacher.consistency=1"}));
  std::vector<Segment> a, b;
  for (int i = 0; i < 400; ++i) {
    a.push_back(frame(2 * i, (i % 20) / 20.0, i % 7 == 0));
    b.push_back(frame(2 * i + 1, ((i * 7) % 20) / 20.0, i % 5 == 0));
  }
  const auto ra = ratings(*t, a), rb = ratings(*t, b);
  const auto p = t->compare(a, b);
  int checked = 0, wrong_truth = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_TRUE(p[i].ok());
    if (ra[i] != rb[i]) {
      ++checked;
      EXPECT_EQ(*p[i].preference, ra[i] > rb[i] ? 0 : 1) << i;
    }
    const double ta = a[i].success[0] ? 2 : a[i].progress[0], tb = b[i].success[0] ? 2 : b[i].progress[0];
    if (ta != tb) wrong_truth += *p[i].preference != (ta > tb ? 0 : 1);
  }
  EXPECT_GT(checked, 100);
  EXPECT_GT(wrong_truth, 10);  // and it is not the ground truth
}

TEST(SyntheticTeacher, OldConfigsStillWork) {
  // n-1 thresholds (the old form): the last one, the old Good cut, no longer applies.
  auto old = make_teacher(synthetic({"teacher.thresholds=[0.2, 0.6]"}));
  EXPECT_EQ(ratings(*old, {frame(1, 0.1, false), frame(2, 0.3, false), frame(3, 0.7, false)}),
            (std::vector<int>{0, 1, 1}));
  // teacher.accuracy keeps its per-query draw: repeated identical frames get differing answers.
  auto coin = make_teacher(synthetic({"teacher.accuracy=0.6", "teacher.seed=1"}));
  const auto r = ratings(*coin, std::vector<Segment>(400, frame(1, 0.1, false)));
  const double right = std::count(r.begin(), r.end(), 0) / 400.0;
  EXPECT_NEAR(right, 0.6, 0.08);
  EXPECT_NO_THROW(make_teacher(synthetic({"teacher.confusion=[1,0,0, 0,1,0, 0,0,1]"})));
  try {
    make_teacher(synthetic({"teacher.accuracy=0.8", "teacher.noise=0.3"}));
    FAIL() << "two noise models accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("teacher.noise"), std::string::npos);
  }
  EXPECT_THROW(make_teacher(synthetic({"teacher.thresholds=[0.1, 0.2, 0.3]"})), Error);
  EXPECT_THROW(make_teacher(synthetic({"teacher.noise=-1"})), Error);
  EXPECT_THROW(make_teacher(synthetic({"teacher.consistency=2"})), Error);
  EXPECT_THROW(make_teacher(synthetic({"teacher.label_from=return", "teacher.noise=0.1"})), Error);
}

TEST(SyntheticTeacher, ARepeatedImageWeighsAsOneStep) {
  EXPECT_EQ(run_weights({test_image(1), test_image(2), test_image(2), test_image(1)}),
            (std::vector<double>{1, 0.5, 0.5, 1}));
  EXPECT_EQ(normalized_progress({-0.25, -0.125, 0.0, -0.0625}), (std::vector<double>{0, 0.5, 1, 0.75}));
}

// The scripted expert of `task` as the consistency command records it (500 steps), at 32 px:
// the error model sees an image only through its identity, so the size does not matter.
Trajectory expert(const std::string& task) {
  auto env = env::make_env(Config::resolve(env::env_config_schema(), {}, {"task=" + task, "image_size=32"}));
  env::RolloutOptions o;
  o.episodes = 1;
  o.record_dir = temp_dir("expert_" + task);
  env::run_rollouts(*env, o);
  return load_recording(o.record_dir, 0);
}

struct Preset {
  const char* task;
  const char* file;
  double paper;  // appendix F
  double tolerance;  // ~3 sd of a 4-seed mean of 10 trials (from the spread over 10 seeds)
};

class PresetAccuracy : public ::testing::TestWithParam<Preset> {};

TEST_P(PresetAccuracy, ReproducesThePapersFigureOnTheExpert) {
  const Preset& p = GetParam();
  const Trajectory traj = expert(p.task);
  const std::string file = std::string(ERLVLM_SOURCE_DIR) + "/configs/teachers/" + p.file;
  double sum = 0;
  const int seeds = 4;
  for (int s = 0; s < seeds; ++s) {
    auto t = make_teacher(synthetic({"teacher.seed=" + std::to_string(s)}, {file}));
    sum += check_consistency(*t, traj, 10).accuracy_mean;
  }
  EXPECT_NEAR(sum / seeds, p.paper, p.tolerance) << p.task;
  std::printf("%s: accuracy %.3f over %d seeds (paper %.3f)\n", p.task, sum / seeds, seeds, p.paper);
  // The preset's noise is what the calibration finds.
  const Config c = synthetic({}, {file});
  EXPECT_NEAR(calibrate_noise(traj, c, p.paper, 10, 4), c.get_double("teacher.noise"),
              0.25 * c.get_double("teacher.noise"));
}

INSTANTIATE_TEST_SUITE_P(Paper, PresetAccuracy,
                         ::testing::Values(Preset{"sweep-into", "synthetic_sweep_into.yaml", 0.90, 0.05},
                                           Preset{"drawer-open", "synthetic_drawer_open.yaml", 0.65, 0.03},
                                           Preset{"soccer", "synthetic_soccer.yaml", 0.668, 0.02}),
                         [](const auto& info) {
                           std::string n = info.param.task;
                           n.erase(std::remove(n.begin(), n.end(), '-'), n.end());
                           return n;
                         });

}  // namespace
}  // namespace erlvlm::teacher

// Prompt templates, answer parsing, the synthetic teacher, tiling, the store's export and the
// consistency check: everything that needs no server.
#include <cmath>
#include <filesystem>
#include <fstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/teacher/client.h"
#include "erlvlm/teacher/consistency.h"
#include "erlvlm/teacher/prompts.h"
#include "erlvlm/teacher/store.h"
#include "erlvlm/teacher/tiling.h"
#include "fake_vlm.h"
#include "helpers.h"

namespace erlvlm::teacher {
namespace {

using namespace testing;
namespace fs = std::filesystem;
const std::vector<std::string> kLabels = {"Bad", "Average", "Good"};

TEST(Parse, SingleLabels) {
  EXPECT_EQ(parse_label("Good", kLabels).ratings, std::vector<int>{2});
  EXPECT_EQ(parse_label("  good.\n", kLabels).ratings, std::vector<int>{2});
  EXPECT_EQ(parse_label("**Average**", kLabels).ratings, std::vector<int>{1});
  EXPECT_EQ(parse_label("Rating: Bad", kLabels).ratings, std::vector<int>{0});
  EXPECT_EQ(parse_label("{\"rating\": \"Good\"}", kLabels).ratings, std::vector<int>{2});
  EXPECT_EQ(parse_label("\"Bad\"", kLabels).ratings, std::vector<int>{0});
  // A "Rating:" line decides even when the reasoning names other labels.
  EXPECT_EQ(parse_label("Not Bad, not Good.\nRating: Average", kLabels).ratings, std::vector<int>{1});
  EXPECT_FALSE(parse_label("Excellent", kLabels).ok());
  EXPECT_FALSE(parse_label("Between Bad and Good", kLabels).ok());  // ambiguous
  EXPECT_FALSE(parse_label("Goodness", kLabels).ok());              // whole words only
  const std::vector<std::string> five = default_labels(5);
  EXPECT_EQ(parse_label("Very Good", five).ratings, std::vector<int>{4});
  EXPECT_EQ(parse_label("very bad", five).ratings, std::vector<int>{0});
  EXPECT_EQ(parse_label("Good", five).ratings, std::vector<int>{3});
}

TEST(Parse, Lists) {
  EXPECT_EQ(parse_label_list("[Bad, Average, Good]", kLabels, 3).ratings, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(parse_label_list("[\"Good\",\"Good\"]", kLabels, 2).ratings, (std::vector<int>{2, 2}));
  EXPECT_EQ(parse_label_list("{\"ratings\": [\"Bad\"]}", kLabels, 1).ratings, (std::vector<int>{0}));
  EXPECT_EQ(parse_label_list("1. Bad\n2. **Good**", kLabels, 2).ratings, (std::vector<int>{0, 2}));
  EXPECT_FALSE(parse_label_list("[Bad, Good]", kLabels, 3).ok());
  EXPECT_FALSE(parse_label_list("[Bad, Superb]", kLabels, 2).ok());
}

TEST(Parse, Preferences) {
  EXPECT_EQ(parse_preference("0"), 0);
  EXPECT_EQ(parse_preference("1\n"), 1);
  EXPECT_EQ(parse_preference(" -1"), -1);
  EXPECT_EQ(parse_preference("Answer: 1."), 1);
  EXPECT_FALSE(parse_preference("2").has_value());
  EXPECT_FALSE(parse_preference("Image two").has_value());
}

TEST(Prompts, RenderAndValidate) {
  EXPECT_EQ(render_template("a {task} b {{x}}", {{"task", "T"}}, "k"), "a T b {x}");
  EXPECT_THROW(render_template("{nope}", {{"task", "T"}}, "k"), Error);
  EXPECT_EQ(template_placeholders("{a} {{b}} {c}"), (std::vector<std::string>{"a", "c"}));
  PromptSet p = default_prompts();
  EXPECT_NE(p.analysis.find("{task}"), std::string::npos);
  EXPECT_NE(p.rating.find("{analysis}"), std::string::npos);
}

TEST(Labels, DefaultsAndMismatch) {
  auto c = Config::resolve(teacher_config_schema(), {}, {"num_ratings=4"});
  EXPECT_EQ(resolve_labels(c), (std::vector<std::string>{"Very Bad", "Bad", "Good", "Very Good"}));
  auto bad = Config::resolve(teacher_config_schema(), {}, {"num_ratings=4", "rating_labels=[a, b]"});
  EXPECT_THROW(resolve_labels(bad), Error);
}

Config synthetic(std::vector<std::string> extra) {
  extra.push_back("teacher.kind=synthetic");
  return Config::resolve(teacher_config_schema(), {}, extra);
}

Segment truth(double progress, bool success, std::optional<double> ret = std::nullopt) {
  Segment s;
  s.frames = {Image(2, 2)};
  s.progress = {progress};
  s.success = {success};
  s.env_return = ret;
  return s;
}

TEST(Synthetic, PerfectTeacherFollowsThresholdsAndSuccess) {
  auto t = make_teacher(synthetic({}));
  auto a = t->rate({truth(0.1, false), truth(0.5, false), truth(0.9, false), truth(0.2, true)});
  EXPECT_EQ(*a[0].rating, 0);
  EXPECT_EQ(*a[1].rating, 1);
  EXPECT_EQ(*a[2].rating, 1);  // Good means success, however far the progress
  EXPECT_EQ(*a[3].rating, 2);
  EXPECT_EQ(a[3].label, "Good");
  auto custom = make_teacher(synthetic({"teacher.thresholds=[0.8]"}));
  EXPECT_EQ(*custom->rate({truth(0.5, false)})[0].rating, 0);
}

TEST(Synthetic, LegacyAccuracyMatchesConfigured) {
  // The paper's Drawer Open figure: 65 %. 20,000 draws: sampling sd 0.34 %; allow 4 sd.
  const int n = 20000;
  std::vector<Segment> segs;
  for (int i = 0; i < n; ++i) segs.push_back(truth((i % 100) / 100.0, i % 7 == 0));
  for (double acc : {0.65, 0.9}) {
    auto t = make_teacher(synthetic({"teacher.accuracy=" + std::to_string(acc), "teacher.seed=3"}));
    auto perfect = make_teacher(synthetic({}));
    auto got = t->rate(segs), want = perfect->rate(segs);
    int right = 0;
    for (int i = 0; i < n; ++i) right += *got[i].rating == *want[i].rating;
    double sd = std::sqrt(acc * (1 - acc) / n);
    EXPECT_NEAR(static_cast<double>(right) / n, acc, 4 * sd) << acc;
  }
}

TEST(Synthetic, ConfusionMatrixRowsAreSampled) {
  // True class 0 answers 1 always; class 2 answers 2 or 0 half and half.
  auto t = make_teacher(synthetic({"teacher.confusion=[0,1,0, 0,1,0, 0.5,0,0.5]"}));
  std::vector<Segment> segs(4000, truth(0.0, true));
  auto a = t->rate(segs);
  int top = 0;
  for (const auto& x : a) {
    top += *x.rating == 2;
    EXPECT_NE(*x.rating, 1);
  }
  EXPECT_NEAR(top / 4000.0, 0.5, 0.04);
  EXPECT_EQ(*t->rate({truth(0.0, false)})[0].rating, 1);
  EXPECT_THROW(make_teacher(synthetic({"teacher.confusion=[1,0]"})), Error);
  EXPECT_THROW(make_teacher(synthetic({"teacher.confusion=[1,1,0, 0,1,0, 0,0,1]"})), Error);
}

TEST(Synthetic, SeededAndReturnBins) {
  auto a = make_teacher(synthetic({"teacher.accuracy=0.5", "teacher.seed=9"}));
  auto b = make_teacher(synthetic({"teacher.accuracy=0.5", "teacher.seed=9"}));
  std::vector<Segment> segs(50, truth(0.5, false));
  auto ra = a->rate(segs), rb = b->rate(segs);
  for (size_t i = 0; i < segs.size(); ++i) EXPECT_EQ(*ra[i].rating, *rb[i].rating);
  auto r = make_teacher(synthetic({"teacher.label_from=return", "teacher.return_range=[0, 30]"}));
  auto x = r->rate({truth(0, false, 5.0), truth(0, false, 15.0), truth(0, false, 29.0)});
  EXPECT_EQ(*x[0].rating, 0);
  EXPECT_EQ(*x[1].rating, 1);
  EXPECT_EQ(*x[2].rating, 2);
}

TEST(Synthetic, NoGroundTruthIsAFailureAndMultiFrameRatesTransitions) {
  auto t = make_teacher(synthetic({}));
  auto a = t->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::NoGroundTruth);
  EXPECT_FALSE(a.rating.has_value());
  Segment s;
  s.frames = {Image(2, 2), Image(2, 2), Image(2, 2)};
  s.progress = {0.0, 0.5, 0.9};
  s.success = {false, false, true};
  auto m = t->rate({s})[0];
  EXPECT_EQ(m.transition_ratings, (std::vector<int>{1, 2}));
  auto p = t->compare({truth(0.2, false), truth(0.5, false)}, {truth(0.9, false), truth(0.5, false)});
  EXPECT_EQ(*p[0].preference, 1);
  EXPECT_EQ(*p[1].preference, -1);
}

TEST(Tiling, GridWithLabels) {
  std::vector<Image> frames(5, Image(20, 10));
  Image t = tile_frames(frames, 4);
  EXPECT_EQ(t.width, 4 * 20 + 3 * 4);
  EXPECT_EQ(t.height, 2 * 10 + 4);
  // The label box is drawn (black) with white glyph pixels in the top-left of a tile.
  int white = 0;
  for (int y = 0; y < 10; ++y)
    for (int x = 0; x < 20; ++x) white += t.at(x, y)[0] == 255;
  EXPECT_GT(white, 5);
  EXPECT_THROW(tile_frames({}, 4), Error);
}

TEST(Client, Pieces) {
  EXPECT_EQ(base64_encode({'M', 'a', 'n'}), "TWFu");
  EXPECT_EQ(base64_encode({'M', 'a'}), "TWE=");
  EXPECT_EQ(base64_encode({'M'}), "TQ==");
  auto b = parse_base_url("https://example.com:8443/v1/", "k");
  EXPECT_EQ(b.scheme_host_port, "https://example.com:8443");
  EXPECT_EQ(b.path, "/v1");
  EXPECT_THROW(parse_base_url("example.com", "k"), Error);
  KeyPool keys({"abcdefgh", "12345678"});
  EXPECT_EQ(keys.redact("x abcdefgh y 12345678"), "x [redacted] y [redacted]");
  EXPECT_TRUE(keys.appears_in("..abcdefgh.."));
  // A key too short to be a secret is never matched: key "o" must not turn "Good" into
  // "G[redacted][redacted]d".
  KeyPool short_key({"o"});
  EXPECT_EQ(short_key.redact("Good"), "Good");
  EXPECT_FALSE(short_key.appears_in("Good"));
  Budget budget(2);
  EXPECT_TRUE(budget.try_take());
  EXPECT_TRUE(budget.try_take());
  EXPECT_FALSE(budget.try_take());
  std::mt19937_64 rng(1);
  RetryPolicy p;
  for (int k = 0; k < 10; ++k) {
    double w = p.backoff(k, rng);
    EXPECT_GE(w, 0.5 * std::min(60.0, std::pow(2.0, k)));
    EXPECT_LE(w, std::min(60.0, std::pow(2.0, k)));
  }
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(Store, ExportsTheRatingDatasetFormat) {
  std::string store = temp_dir("export_store"), out = temp_dir("export_out");
  FakeVlm server([](const Recorded& r, int) {
    if (!r.has_image) {
      std::string p = r.body["contents"][0]["parts"][0]["text"];
      return gemini_text(p.find("transitions") != std::string::npos ? "[Bad, Good]" : "Average");
    }
    return gemini_text("seen");
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.cache_dir=" + store}));
  Segment multi;
  multi.frames = {test_image(5), test_image(6), test_image(7)};
  multi.actions = {"open", "pull"};
  auto a = t->rate({one_frame(1), one_frame(2), multi});
  for (const auto& x : a) ASSERT_TRUE(x.ok()) << x.error;
  // One frame per line and two per line cannot share a dataset: choose.
  EXPECT_THROW(export_dataset(store, out), Error);
  ExportOptions singles;
  singles.frames = 1;
  singles.overwrite = true;
  auto s1 = export_dataset(store, out + "_singles", singles);
  EXPECT_EQ(s1.ratings, 2);
  EXPECT_EQ(s1.other_length, 2);
  ExportOptions pairs;
  pairs.frames = 2;
  pairs.overwrite = true;
  auto summary = export_dataset(store, out, pairs);
  EXPECT_EQ(summary.entries, 3);
  EXPECT_EQ(summary.ratings, 2);  // one line per transition of the multi-frame segment
  std::ifstream in(out + "/ratings.jsonl");
  std::string line;
  int lines = 0, with_actions = 0;
  while (std::getline(in, line)) {
    auto j = nlohmann::json::parse(line);
    ++lines;
    EXPECT_EQ(j["teacher"], "gemini:gemini-2.5-flash");
    EXPECT_EQ(j["text"], "seen");
    int r = j["rating"];
    EXPECT_TRUE(r >= 0 && r <= 2);
    for (const auto& f : j["frames"]) {
      EXPECT_TRUE(fs::exists(out + "/" + f.get<std::string>())) << f;
      EXPECT_EQ(load_image(out + "/" + f.get<std::string>()).width, 16);
    }
    if (j.contains("actions")) {
      ++with_actions;
      EXPECT_EQ(j["frames"].size(), 2u);
    }
  }
  EXPECT_EQ(lines, 2);
  EXPECT_EQ(with_actions, 2);
  std::string yaml = read_file(out + "/dataset.yaml");
  EXPECT_NE(yaml.find("num_ratings: 3"), std::string::npos);
  EXPECT_NE(yaml.find("rating_labels: [\"Bad\", \"Average\", \"Good\"]"), std::string::npos);
  EXPECT_NE(yaml.find("task_description: \"The drawer is opened.\""), std::string::npos);
  pairs.overwrite = false;
  EXPECT_THROW(export_dataset(store, out, pairs), Error);  // no silent overwrite
}

// A recording in the env module's format: DIR/episode_000/frame_0000.png, DIR/index.jsonl.
std::string make_recording(int steps) {
  std::string dir = temp_dir("recording");
  fs::create_directories(dir + "/episode_000");
  std::string index;
  for (int s = 0; s < steps; ++s) {
    char name[64];
    std::snprintf(name, sizeof name, "episode_000/frame_%04d.png", s);
    save_png(dir + "/" + name, test_image(s, 8, 8));
    double progress = static_cast<double>(s) / (steps - 1);
    nlohmann::json j = {{"episode", 0}, {"step", s}, {"frames", {name}}, {"action", {0.1, 0.2}},
                        {"reward", progress}, {"progress", progress}, {"success", progress >= 0.7}};
    index += j.dump() + "\n";
  }
  write_file_atomic(dir + "/index.jsonl", index);
  return dir;
}

TEST(Consistency, FromARecordingWithTheSyntheticTeacher) {
  std::string rec = make_recording(20);
  auto traj = load_recording(rec, 0, 2);
  ASSERT_EQ(traj.frames.size(), 10u);
  EXPECT_EQ(traj.steps[1], 2);
  auto perfect = make_teacher(synthetic({}));
  auto r = check_consistency(*perfect, traj, 4);
  EXPECT_DOUBLE_EQ(r.mean_agreement, 1.0);
  EXPECT_DOUBLE_EQ(r.accuracy_mean, 1.0);
  EXPECT_EQ(r.ratings.size(), 4u);
  auto noisy = make_teacher(synthetic({"teacher.accuracy=0.6", "teacher.seed=1"}));
  auto n = check_consistency(*noisy, load_recording(rec, 0), 10);
  EXPECT_LT(n.mean_agreement, 1.0);
  EXPECT_LT(n.accuracy_mean, 1.0);
  std::string out = temp_dir("consistency_out");
  write_consistency_report(n, kLabels, "test", out);
  EXPECT_GT(fs::file_size(out + "/consistency.png"), 1000u);
  auto j = nlohmann::json::parse(read_file(out + "/consistency.json"));
  EXPECT_EQ(j["ratings"].size(), 10u);
  EXPECT_THROW(load_recording(rec, 3), Error);
}

}  // namespace
}  // namespace erlvlm::teacher

// The shipped teacher configs, and the `erlvlm rate` / `erlvlm consistency` commands run as a
// user runs them (against a local server).
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/teacher/prompts.h"
#include "fake_vlm.h"
#include "helpers.h"

namespace erlvlm::teacher {
namespace {

using namespace testing;
namespace fs = std::filesystem;

const std::string kConfigs = std::string(ERLVLM_SOURCE_DIR) + "/configs/teachers";

TEST(Configs, EveryShippedTeacherConfigResolvesAndBuilds) {
  setenv("GEMINI_API_KEY", kSecret, 1);
  int n = 0;
  for (const auto& e : fs::directory_iterator(kConfigs)) {
    if (e.path().extension() != ".yaml") continue;
    ++n;
    auto cfg = Config::resolve(teacher_config_schema(), {e.path().string()}, {"teacher.cache_dir=\"\""});
    EXPECT_NO_THROW(make_teacher(cfg)) << e.path();
  }
  EXPECT_GE(n, 6);
}

TEST(Configs, PaperPromptFileEqualsTheBuiltInDefaults) {
  auto file = Config::resolve(teacher_config_schema(), {kConfigs + "/prompts_paper.yaml"}, {});
  auto def = Config::resolve(teacher_config_schema(), {}, {});
  for (const char* k : {"analysis", "rating", "segment_analysis", "segment_rating", "pair_image_1",
                        "pair_image_2", "pair_analysis", "pair_rating"}) {
    std::string key = std::string("teacher.prompt.") + k;
    EXPECT_EQ(file.get_string(key), def.get_string(key)) << key;
  }
  EXPECT_EQ(file.get_string_list("teacher.label_definitions"), def.get_string_list("teacher.label_definitions"));
}

struct Run {
  int rc;
  std::string out;
};
// `cache_home` is the XDG_CACHE_HOME the command sees (the default answer store lives there), so
// that no test writes to the user's own cache.
Run run(const std::string& args, const std::string& cache_home = temp_dir("cli_cache_home")) {
  std::string cmd = "XDG_CACHE_HOME=" + cache_home + " " + std::string(ERLVLM_BINARY_DIR) + "/apps/erlvlm " + args +
                    " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  char buf[4096];
  while (size_t k = fread(buf, 1, sizeof buf, p)) out.append(buf, k);
  int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

// The first line of the output that is a JSON object (progress lines go to stderr, merged here).
nlohmann::json first_json(const std::string& out) {
  size_t start = 0;
  while (start < out.size()) {
    size_t eol = out.find('\n', start);
    if (eol == std::string::npos) eol = out.size();
    if (out[start] == '{') return nlohmann::json::parse(out.substr(start, eol - start));
    start = eol + 1;
  }
  ADD_FAILURE() << "no JSON line in: " << out;
  return nlohmann::json::object();
}

bool have_cli() { return fs::exists(std::string(ERLVLM_BINARY_DIR) + "/apps/erlvlm"); }

TEST(Cli, RatePrintsOneJsonLinePerImageAndFailsIfAnyFailed) {
  if (!have_cli()) GTEST_SKIP() << "erlvlm not built";
  std::string dir = temp_dir("cli_rate");
  save_png(dir + "/good.png", test_image(1));
  FakeVlm server([](const Recorded& r, int) {
    return r.has_image ? openai_text("The drawer is open.") : openai_text("Rating: Good");
  });
  setenv("ERLVLM_TEST_KEY", kSecret, 1);
  std::string common = "--teacher openai --base-url " + server.url() +
                       " --model m --set teacher.api_key_env=ERLVLM_TEST_KEY --cache-dir " + dir + "/store" +
                       " --task \"The drawer is opened.\" ";
  auto ok = run("rate " + common + dir + "/good.png");
  EXPECT_EQ(ok.rc, 0) << ok.out;
  auto j = first_json(ok.out);
  EXPECT_EQ(j["rating"], 2);
  EXPECT_EQ(j["label"], "Good");
  EXPECT_EQ(j["analysis"], "The drawer is open.");
  EXPECT_EQ(j["cached"], false);
  auto again = run("rate " + common + dir + "/good.png " + dir + "/missing.png");
  EXPECT_EQ(again.rc, 2) << again.out;  // an unreadable image is an error before any request
  int before = server.count();
  auto cached = run("rate " + common + dir + "/good.png");
  EXPECT_EQ(server.count(), before);
  EXPECT_NE(cached.out.find("\"cached\":true"), std::string::npos) << cached.out;
  // A server that fails: rating null, an error, exit 1.
  FakeVlm down([](const Recorded&, int) { return openai_error(500, "down"); });
  auto bad = run("rate --teacher openai --base-url " + down.url() +
                 " --model m --set teacher.api_key_env=ERLVLM_TEST_KEY --set teacher.max_retries=0 --task x " +
                 dir + "/good.png");
  EXPECT_EQ(bad.rc, 1) << bad.out;
  auto line = first_json(bad.out);
  EXPECT_TRUE(line["rating"].is_null());
  EXPECT_NE(line["error"].get<std::string>().find("server_error"), std::string::npos);
  for (const auto& r : {ok, again, cached, bad}) EXPECT_EQ(r.out.find(kSecret), std::string::npos);
  // The store exports as a rating dataset.
  auto exported = run("export-ratings --store " + dir + "/store --out " + dir + "/dataset");
  ASSERT_EQ(exported.rc, 0) << exported.out;
  EXPECT_NE(exported.out.find("\"ratings\":1"), std::string::npos) << exported.out;
  EXPECT_TRUE(fs::exists(dir + "/dataset/ratings.jsonl"));
  EXPECT_TRUE(fs::exists(dir + "/dataset/images/000000.png"));
}

// `erlvlm rate` of the same images twice pays once: the answers go to the user's store by default.
TEST(Cli, RateStoresAnswersByDefaultAndNoCacheAsksAgain) {
  if (!have_cli()) GTEST_SKIP() << "erlvlm not built";
  std::string dir = temp_dir("cli_default_store");
  std::string images;
  for (int i = 0; i < 3; ++i) {
    save_png(dir + "/f" + std::to_string(i) + ".png", test_image(i));
    images += " " + dir + "/f" + std::to_string(i) + ".png";
  }
  FakeVlm server([](const Recorded& r, int) {
    return r.has_image ? openai_text("The drawer is open.") : openai_text("Rating: Good");
  });
  setenv("ERLVLM_TEST_KEY", kSecret, 1);
  std::string common = "rate --teacher openai --base-url " + server.url() +
                       " --model m --set teacher.api_key_env=ERLVLM_TEST_KEY --task \"The drawer is opened.\"";
  const std::string home = dir + "/cache";
  auto first = run(common + images, home);
  ASSERT_EQ(first.rc, 0) << first.out;
  EXPECT_EQ(server.count(), 6);
  EXPECT_TRUE(fs::exists(home + "/erlvlm/answers/entries"));
  auto second = run(common + images, home);
  ASSERT_EQ(second.rc, 0) << second.out;
  EXPECT_EQ(server.count(), 6);  // no request
  EXPECT_NE(second.out.find("\"cached\":true"), std::string::npos) << second.out;
  auto uncached = run(common + " --no-cache" + images, home);
  ASSERT_EQ(uncached.rc, 0) << uncached.out;
  EXPECT_EQ(server.count(), 12);
  auto both = run(common + " --no-cache --cache-dir " + dir + "/x" + images, home);
  EXPECT_NE(both.rc, 0);
  EXPECT_NE(both.out.find("--cache-dir"), std::string::npos) << both.out;
  EXPECT_EQ(server.count(), 12);
  for (const auto& e : fs::recursive_directory_iterator(home))
    if (e.is_regular_file()) EXPECT_EQ(read_file(e.path().string()).find(kSecret), std::string::npos) << e.path();
}

TEST(Cli, MissingKeyIsAnErrorBeforeAnyWork) {
  if (!have_cli()) GTEST_SKIP() << "erlvlm not built";
  auto r = run("rate --teacher gemini --set teacher.api_key_env=ERLVLM_UNSET_KEY --task x /nonexistent.png");
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.out.find("erlvlm: error: teacher.kind=gemini needs an API key"), std::string::npos) << r.out;
}

TEST(Cli, ConsistencyFromARecording) {
  if (!have_cli()) GTEST_SKIP() << "erlvlm not built";
  std::string dir = temp_dir("cli_consistency");
  fs::create_directories(dir + "/rec/episode_000");
  std::string index;
  for (int s = 0; s < 6; ++s) {
    std::string name = "episode_000/frame_000" + std::to_string(s) + ".png";
    save_png(dir + "/rec/" + name, test_image(s, 8, 8));
    index += nlohmann::json({{"episode", 0}, {"step", s}, {"frames", {name}}, {"action", {0.0}}, {"reward", 0.0},
                             {"progress", s / 5.0}, {"success", s >= 4}})
                 .dump() +
             "\n";
  }
  write_file_atomic(dir + "/rec/index.jsonl", index);
  auto r = run("consistency --teacher synthetic --task drawer-open --recording " + dir + "/rec --trials 3 --out " +
               dir + "/out");
  ASSERT_EQ(r.rc, 0) << r.out;
  auto j = first_json(r.out);
  EXPECT_EQ(j["steps"], 6);
  EXPECT_DOUBLE_EQ(j["mean_agreement"].get<double>(), 1.0);
  EXPECT_TRUE(fs::exists(dir + "/out/consistency.png"));
}

TEST(Cli, ConsistencyRunsTheTasksExpertWithoutARecording) {
  if (!have_cli()) GTEST_SKIP() << "erlvlm not built";
  std::string dir = temp_dir("cli_consistency_expert");
  auto r = run("consistency --teacher synthetic --task drawer-open --trials 2 --stride 50 --out " + dir +
               "/out --set teacher.accuracy=1");
  if (r.rc != 0 && r.out.find("EGL") != std::string::npos) GTEST_SKIP() << "no EGL: " << r.out;
  ASSERT_EQ(r.rc, 0) << r.out;
  auto j = first_json(r.out);
  EXPECT_EQ(j["steps"], 10);  // every 50th of the expert episode's 500 steps
  EXPECT_DOUBLE_EQ(j["mean_agreement"].get<double>(), 1.0);  // a noiseless teacher agrees with itself
  EXPECT_TRUE(fs::exists(dir + "/out/expert_recording/index.jsonl"));
  EXPECT_TRUE(fs::exists(dir + "/out/consistency.png"));
}

}  // namespace
}  // namespace erlvlm::teacher

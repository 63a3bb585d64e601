// Hostile input and broken servers: endless and trickling bodies, connections closed mid-response,
// huge answers, short API keys; and a store that is written but not read.
#include <chrono>
#include <filesystem>
#include <optional>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/teacher/consistency.h"
#include "erlvlm/teacher/store.h"
#include "fake_vlm.h"
#include "helpers.h"

namespace erlvlm::teacher {
namespace {

using namespace testing;
namespace fs = std::filesystem;

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

// Every stage answers normally except the requests `broken` picks, which get `fault` applied.
FakeVlm::Handler faulty(std::function<bool(int)> broken, std::function<void(Reply&)> fault) {
  return [broken, fault](const Recorded& r, int i) {
    Reply rep = r.has_image ? gemini_text("The drawer is open.") : gemini_text("Good");
    if (broken(i)) fault(rep);
    return rep;
  };
}
bool always(int) { return true; }

TEST(Hostile, AnEndlessBodyIsCutAtTheCapAndRecordedAsAFailure) {
  std::string dir = temp_dir("endless");
  FakeVlm server(faulty(always, [](Reply& r) { r.endless = true; }));
  auto t = make_teacher(fast_config("gemini", server.url(),
                                    {"teacher.max_response_bytes=262144", "teacher.request_deadline_s=2",
                                     "teacher.cache_dir=" + dir}));
  auto start = std::chrono::steady_clock::now();
  auto a = t->rate({one_frame()})[0];
  EXPECT_LT(seconds_since(start), 5.0);
  EXPECT_EQ(a.failure, Failure::TooLarge) << a.error;
  EXPECT_NE(a.error.find("teacher.max_response_bytes=262144"), std::string::npos) << a.error;
  EXPECT_EQ(server.count(), 1);  // not retried: the same server would send it again
  EXPECT_NE(read_file(dir + "/failures.jsonl").find("\"failure\":\"too_large\""), std::string::npos);
}

TEST(Hostile, ATricklingServerIsStoppedAtTheRequestDeadline) {
  // A byte every 0.1 s never trips the 0.5 s read timeout; the 1 s deadline ends the request.
  FakeVlm server(faulty(always, [](Reply& r) { r.trickle_s = 0.1; }));
  auto t = make_teacher(fast_config("gemini", server.url(),
                                    {"teacher.request_deadline_s=1", "teacher.max_retries=0"}));
  auto start = std::chrono::steady_clock::now();
  auto a = t->rate({one_frame()})[0];
  double took = seconds_since(start);
  EXPECT_EQ(a.failure, Failure::Timeout) << a.error;
  EXPECT_NE(a.error.find("teacher.request_deadline_s=1"), std::string::npos) << a.error;
  EXPECT_GE(took, 0.9);
  EXPECT_LT(took, 3.0);
}

TEST(Hostile, AConnectionClosedMidResponseIsATransportErrorAndRetried) {
  FakeVlm flaky(faulty([](int i) { return i == 0; }, [](Reply& r) { r.close_after = 20; }));
  auto t = make_teacher(fast_config("gemini", flaky.url()));
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(flaky.count(), 3);
  EXPECT_EQ(a.stages[0].attempts, 2);
  FakeVlm closing(faulty(always, [](Reply& r) { r.close_after = 20; }));
  auto b = make_teacher(fast_config("gemini", closing.url(), {"teacher.max_retries=1"}))->rate({one_frame()})[0];
  EXPECT_EQ(b.failure, Failure::Transport) << b.error;
  EXPECT_NE(b.error.find("closed before the response was complete"), std::string::npos) << b.error;
  EXPECT_EQ(closing.count(), 2);
}

TEST(Hostile, AHugeAnalysisIsAFailureNeitherSentOnNorStoredNorPrintedWhole) {
  std::string dir = temp_dir("huge_analysis");
  const std::string huge(1 << 20, 'a');
  FakeVlm server([&](const Recorded& r, int) { return r.has_image ? gemini_text(huge) : gemini_text("Good"); });
  auto t = make_teacher(fast_config("gemini", server.url(),
                                    {"teacher.max_answer_bytes=65536", "teacher.cache_dir=" + dir}));
  auto a = t->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::TooLarge) << a.error;
  EXPECT_NE(a.error.find("over teacher.max_answer_bytes=65536"), std::string::npos) << a.error;
  EXPECT_EQ(server.count(), 1);  // no rating request carrying it
  EXPECT_LT(a.analysis().size(), 4096u);
  EXPECT_NE(a.analysis().find("[1048576 bytes]"), std::string::npos);
  EXPECT_TRUE(AnswerStore(dir).keys().empty());
  EXPECT_LT(fs::file_size(dir + "/failures.jsonl"), 8192u);
}

// A short key (a local server's placeholder, "EMPTY" or "o") is no secret: it is sent, and the
// answers that happen to contain it come back as they were.
TEST(Hostile, AShortKeyNeverRewritesAnswers) {
  setenv("ERLVLM_SHORT_KEY", "o", 1);
  FakeVlm server([](const Recorded& r, int) {
    return r.has_image ? openai_text("Good progress: 'o' marks the handle.") : openai_text("Good");
  });
  auto a = make_teacher(fast_config("openai", server.url(), {"teacher.api_key_env=ERLVLM_SHORT_KEY"}))->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(*a.rating, 2);
  EXPECT_EQ(a.analysis(), "Good progress: 'o' marks the handle.");
  EXPECT_EQ(server.requests()[0].headers.at("authorization"), "Bearer o");
}

TEST(Hostile, NewLimitsMustBePositive) {
  for (const char* key : {"teacher.request_deadline_s", "teacher.max_response_bytes", "teacher.max_answer_bytes",
                          "teacher.timeout_s", "teacher.concurrency"}) {
    try {
      make_teacher(fast_config("gemini", "http://127.0.0.1:9", {std::string(key) + "=0"}));
      ADD_FAILURE() << key << ": no error";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(std::string(key) + " must be greater than 0"), std::string::npos)
          << e.what();
    }
  }
}

TEST(Hostile, AStoreThatIsNotReadStillKeepsEveryAnswer) {
  std::string dir = temp_dir("write_only");
  FakeVlm server(faulty([](int) { return false; }, [](Reply&) {}));
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.cache_dir=" + dir, "teacher.cache_read=false"}));
  ASSERT_TRUE(t->rate({one_frame()})[0].ok());
  auto again = t->rate({one_frame()})[0];
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again.cached);
  EXPECT_EQ(server.count(), 4);  // both stages asked again, the stored analysis included
  EXPECT_EQ(AnswerStore(dir).keys().size(), 2u);  // the answer and its analysis
  auto reader = make_teacher(fast_config("gemini", server.url(), {"teacher.cache_dir=" + dir}));
  EXPECT_TRUE(reader->rate({one_frame()})[0].cached);
  EXPECT_EQ(server.count(), 4);
}

// A recording (`env rollout --record`) names its frames inside its folder; a line that points
// elsewhere or holds a field of the wrong type is one error naming the line.
TEST(Hostile, ARecordingReadsOnlyItsOwnFramesAndNamesABadLine) {
  const std::string dir = temp_dir("recording");
  save_png(dir + "/f.png", one_frame().frames[0]);
  auto expect_refused = [&](const std::string& line, const std::string& needle) {
    write_file_atomic(dir + "/index.jsonl", "{\"episode\": 0, \"frames\": [\"f.png\"]}\n" + line + "\n");
    try {
      load_recording(dir, 0, 1);
      ADD_FAILURE() << "accepted " << line;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("index.jsonl:2: "), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_refused("{\"episode\": 0, \"frames\": [\"../../etc/passwd\"]}", "leaves its folder");
  expect_refused("{\"episode\": 0, \"frames\": [\"/etc/passwd\"]}", "is absolute");
  expect_refused("{\"episode\": \"zero\", \"frames\": [\"f.png\"]}", "wrong type");
  expect_refused("{\"episode\": 0, \"frames\": [3]}", "no \"frames\"");
  write_file_atomic(dir + "/index.jsonl", "{\"episode\": 0, \"frames\": [\"f.png\"], \"success\": true}\n");
  EXPECT_EQ(load_recording(dir, 0, 1).frames.size(), 1u);
}

// The consistency picture: labels, title and the output folder's name reach gnuplot as inert
// text, whatever shell or gnuplot syntax they hold.
TEST(Hostile, NothingInAConsistencyReportRunsAsCode) {
  const std::string root = temp_dir("consistency_hostile");
  const std::string hostile = "`touch PWNED`$(touch PWNED)';touch PWNED;'\"|<x@y\n";
  ConsistencyResult r;
  r.num_ratings = 3;
  r.success = {false, true};
  r.steps = {0, 1};
  r.ratings = {{0, 2}, {1, std::nullopt}};
  r.agreement = {1.0, 1.0};
  r.accuracy = {1.0, 1.0};
  const fs::path cwd = fs::current_path();
  fs::current_path(root);
  const std::string out = root + "/x';touch PWNED;'`touch PWNED`";
  EXPECT_NO_THROW(write_consistency_report(r, {"Bad" + hostile, "Avg`touch PWNED`", "Good"}, "drawer" + hostile, out));
  fs::current_path(cwd);
  EXPECT_TRUE(fs::exists(out + "/consistency.png"));
  for (const auto& e : fs::recursive_directory_iterator(root)) EXPECT_NE(e.path().filename(), "PWNED") << e.path();
}

}  // namespace
}  // namespace erlvlm::teacher

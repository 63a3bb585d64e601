// The gemini teacher against a local server speaking the generateContent wire format.
#include <chrono>
#include <filesystem>
#include <fstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/teacher/client.h"
#include "fake_vlm.h"
#include "helpers.h"

namespace erlvlm::teacher {
namespace {

using namespace testing;
using nlohmann::json;

// A model that analyses (stage 1, with the image) and then answers `rating`.
FakeVlm::Handler two_stage(std::string rating) {
  return [rating](const Recorded& r, int) {
    return r.has_image ? gemini_text("The drawer handle is pulled out fully.") : gemini_text(rating);
  };
}

TEST(Gemini, RequestBodiesFollowTheTwoStageProtocol) {
  FakeVlm server(two_stage("Good"));
  auto cfg = fast_config("gemini", server.url(),
                         {"teacher.analysis_model=pro-x", "teacher.rating_model=flash-y"});
  auto t = make_teacher(cfg);
  EXPECT_EQ(t->name(), "gemini:flash-y");
  auto answers = t->rate({one_frame()});
  ASSERT_EQ(answers.size(), 1u);
  ASSERT_TRUE(answers[0].ok()) << answers[0].error;
  EXPECT_EQ(*answers[0].rating, 2);
  EXPECT_EQ(answers[0].label, "Good");
  EXPECT_EQ(answers[0].analysis(), "The drawer handle is pulled out fully.");
  EXPECT_EQ(answers[0].stages.size(), 2u);
  EXPECT_EQ(answers[0].input_tokens, 600);
  EXPECT_FALSE(answers[0].cached);
  EXPECT_TRUE(answers[0].counted_against_budget);

  auto reqs = server.requests();
  ASSERT_EQ(reqs.size(), 2u);
  // Stage 1: image first, then the analysis prompt with the task; temperature 0; filters off.
  EXPECT_EQ(reqs[0].path, "/v1beta/models/pro-x:generateContent");
  EXPECT_EQ(reqs[0].headers["x-goog-api-key"], kSecret);
  EXPECT_EQ(reqs[0].headers["content-type"], "application/json");
  const auto& parts = reqs[0].body["contents"][0]["parts"];
  ASSERT_EQ(parts.size(), 2u);
  EXPECT_EQ(parts[0]["inlineData"]["mimeType"], "image/png");
  EXPECT_EQ(parts[0]["inlineData"]["data"], base64_encode(encode_png(test_image())));
  std::string prompt = parts[1]["text"];
  EXPECT_NE(prompt.find("performing the task The drawer is opened."), std::string::npos) << prompt;
  EXPECT_EQ(reqs[0].body["generationConfig"]["temperature"], 0.0);
  EXPECT_FALSE(reqs[0].body["generationConfig"].contains("responseMimeType"));
  EXPECT_EQ(reqs[0].body["safetySettings"].size(), 4u);
  EXPECT_EQ(reqs[0].body["safetySettings"][3]["category"], "HARM_CATEGORY_DANGEROUS_CONTENT");
  EXPECT_EQ(reqs[0].body["safetySettings"][3]["threshold"], "BLOCK_NONE");
  // Stage 2: text only, the analysis then the rating question, constrained to the labels.
  EXPECT_EQ(reqs[1].path, "/v1beta/models/flash-y:generateContent");
  std::string rating_prompt = reqs[1].body["contents"][0]["parts"][0]["text"];
  EXPECT_EQ(rating_prompt.find("The drawer handle is pulled out fully."), 0u);
  EXPECT_NE(rating_prompt.find("[Bad, Average, Good]"), std::string::npos);
  EXPECT_EQ(reqs[1].body["generationConfig"]["responseMimeType"], "text/x.enum");
  EXPECT_EQ(reqs[1].body["generationConfig"]["responseSchema"]["enum"],
            json::array({"Bad", "Average", "Good"}));
  EXPECT_FALSE(reqs[1].body["generationConfig"].contains("thinkingConfig"));
}

TEST(Gemini, ThinkingBudgetPerStage) {
  FakeVlm server(two_stage("Good"));
  make_teacher(fast_config("gemini", server.url(), {"teacher.rating_thinking_budget=0"}))->rate({one_frame()});
  auto reqs = server.requests();
  EXPECT_FALSE(reqs[0].body["generationConfig"].contains("thinkingConfig"));
  EXPECT_EQ(reqs[1].body["generationConfig"]["thinkingConfig"]["thinkingBudget"], 0);
}

// Gemini 3 takes a thinking level instead of a budget; the thought tokens it spends are output
// tokens (usageMetadata.thoughtsTokenCount, outside candidatesTokenCount).
TEST(Gemini, ThinkingLevelPerStageAndThoughtTokensCounted) {
  FakeVlm server([](const Recorded& r, int) {
    return r.has_image ? gemini_text("The drawer is open.", "STOP", 40) : gemini_text("Good", "STOP", 40);
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.analysis_thinking_level=low"}));
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  auto reqs = server.requests();
  EXPECT_EQ(reqs[0].body["generationConfig"]["thinkingConfig"], json({{"thinkingLevel", "low"}}));
  EXPECT_FALSE(reqs[1].body["generationConfig"].contains("thinkingConfig"));
  EXPECT_EQ(a.stages[0].reasoning_tokens, 40);
  EXPECT_EQ(a.reasoning_tokens, 80);
  EXPECT_EQ(a.output_tokens, 2 * (7 + 40));
  EXPECT_EQ(t->stats().reasoning_tokens, 80);
  EXPECT_EQ(t->stats().input_tokens, 600);
  EXPECT_NE(a.stages[0].sent.find("\"thinkingLevel\":\"low\""), std::string::npos) << a.stages[0].sent;
}

TEST(Gemini, ABudgetAndALevelForOneStageIsAnErrorBeforeAnyWork) {
  auto cfg = fast_config("gemini", "http://127.0.0.1:9",
                         {"teacher.rating_thinking_budget=0", "teacher.rating_thinking_level=low"});
  try {
    make_teacher(cfg);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("teacher.rating_thinking_budget and teacher.rating_thinking_level"),
              std::string::npos) << e.what();
  }
  // One stage with a budget and the other with a level is fine.
  EXPECT_NO_THROW(make_teacher(fast_config("gemini", "http://127.0.0.1:9",
                                           {"teacher.rating_thinking_budget=0", "teacher.analysis_thinking_level=high"})));
}

TEST(Gemini, RetriesA429HonouringRetryInfo) {
  FakeVlm server([](const Recorded& r, int i) {
    if (i == 0) return gemini_error(429, "RESOURCE_EXHAUSTED", "quota", "0.3s", "GenerateRequestsPerMinute");
    return r.has_image ? gemini_text("analysis") : gemini_text("Bad");
  });
  auto t = make_teacher(fast_config("gemini", server.url()));
  auto start = std::chrono::steady_clock::now();
  auto a = t->rate({one_frame()})[0];
  double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(*a.rating, 0);
  EXPECT_GE(took, 0.3);  // waited the hint, not the 10 ms backoff
  EXPECT_EQ(server.count(), 3);
  EXPECT_EQ(a.stages[0].attempts, 2);
  EXPECT_EQ(t->stats().retries, 1);
}

TEST(Gemini, RetriesA429WithTheHintOnlyInTheMessage) {
  FakeVlm server([](const Recorded& r, int i) {
    if (i == 0) return gemini_error(429, "RESOURCE_EXHAUSTED", "Quota exceeded. Please retry in 0.2s.");
    return r.has_image ? gemini_text("analysis") : gemini_text("Good");
  });
  auto t = make_teacher(fast_config("gemini", server.url()));
  auto start = std::chrono::steady_clock::now();
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_GE(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 0.2);
}

TEST(Gemini, RetriesA429WithoutHintAnd5xx) {
  FakeVlm server([](const Recorded& r, int i) {
    if (i == 0) return gemini_error(429, "RESOURCE_EXHAUSTED", "quota");
    if (i == 1) return gemini_error(500, "INTERNAL", "oops");
    if (i == 2) return gemini_error(503, "UNAVAILABLE", "overloaded");
    return r.has_image ? gemini_text("analysis") : gemini_text("Average");
  });
  auto t = make_teacher(fast_config("gemini", server.url()));
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(*a.rating, 1);
  EXPECT_EQ(server.count(), 5);
}

TEST(Gemini, PersistentServerErrorIsAFailureNotARating) {
  FakeVlm server([](const Recorded&, int) { return gemini_error(503, "UNAVAILABLE", "overloaded"); });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.max_retries=2"}));
  auto a = t->rate({one_frame()})[0];
  EXPECT_FALSE(a.ok());
  EXPECT_FALSE(a.rating.has_value());
  EXPECT_EQ(a.failure, Failure::ServerError);
  EXPECT_NE(a.error.find("after 3 attempts"), std::string::npos) << a.error;
  EXPECT_EQ(server.count(), 3);
  EXPECT_EQ(t->stats().failures.at("server_error"), 1);
}

TEST(Gemini, AHintLongerThanAllowedFailsWithoutWaiting) {
  FakeVlm server([](const Recorded&, int) {
    return gemini_error(429, "RESOURCE_EXHAUSTED", "quota", "3600s", "GenerateRequestsPerMinute");
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.max_retry_wait_s=5"}));
  auto a = t->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::RateLimited);
  EXPECT_NE(a.error.find("3600"), std::string::npos) << a.error;
  EXPECT_EQ(server.count(), 1);
}

TEST(Gemini, HungConnectionTimesOutAndIsRecorded) {
  FakeVlm server([](const Recorded&, int) {
    Reply r;
    r.hang = true;
    return r;
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.timeout_s=0.2", "teacher.max_retries=1"}));
  auto start = std::chrono::steady_clock::now();
  auto a = t->rate({one_frame()})[0];
  double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(a.failure, Failure::Timeout) << a.error;
  EXPECT_EQ(server.count(), 2);
  EXPECT_LT(took, 2.0);
}

TEST(Gemini, MalformedJsonIsRetriedThenSucceeds) {
  FakeVlm server([](const Recorded& r, int i) {
    if (i == 0) {
      Reply bad;
      bad.body = "{\"candidates\": [";
      return bad;
    }
    return r.has_image ? gemini_text("analysis") : gemini_text("Good");
  });
  auto t = make_teacher(fast_config("gemini", server.url()));
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(server.count(), 3);
}

TEST(Gemini, SafetyBlocksAreFailuresAndNotRetried) {
  FakeVlm server([](const Recorded&, int) { return gemini_text("", "SAFETY"); });
  auto t = make_teacher(fast_config("gemini", server.url()));
  auto a = t->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::Blocked);
  EXPECT_NE(a.error.find("SAFETY"), std::string::npos);
  EXPECT_EQ(server.count(), 1);

  FakeVlm blocked([](const Recorded&, int) {
    return json_reply({{"promptFeedback", {{"blockReason", "PROHIBITED_CONTENT"}}}});
  });
  auto t2 = make_teacher(fast_config("gemini", blocked.url()));
  auto b = t2->rate({one_frame()})[0];
  EXPECT_EQ(b.failure, Failure::Blocked);
  EXPECT_FALSE(b.rating.has_value());
}

TEST(Gemini, EmptyAndTruncatedAnswersAreFailures) {
  FakeVlm empty([](const Recorded&, int) { return json_reply({{"candidates", json::array()}}); });
  EXPECT_EQ(make_teacher(fast_config("gemini", empty.url()))->rate({one_frame()})[0].failure, Failure::Empty);
  FakeVlm cut([](const Recorded&, int) { return gemini_text("", "MAX_TOKENS"); });
  EXPECT_EQ(make_teacher(fast_config("gemini", cut.url()))->rate({one_frame()})[0].failure, Failure::Truncated);
  EXPECT_EQ(cut.count(), 2);  // asked once more with twice the cap
  EXPECT_EQ(cut.requests()[1].body["generationConfig"]["maxOutputTokens"], 2048);
  // A model that needs the larger cap gets it once.
  FakeVlm thinker([](const Recorded& r, int) {
    if (r.body["generationConfig"]["maxOutputTokens"] == 1024) return gemini_text("", "MAX_TOKENS");
    return r.has_image ? gemini_text("analysis") : gemini_text("Good");
  });
  auto a = make_teacher(fast_config("gemini", thinker.url()))->rate({one_frame()})[0];
  EXPECT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(thinker.count(), 4);
}

TEST(Gemini, AnAnswerOutsideTheScaleIsReaskedThenFailed) {
  FakeVlm server(two_stage("Excellent"));
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.parse_retries=1"}));
  auto a = t->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::OutOfScale);
  EXPECT_FALSE(a.rating.has_value());
  EXPECT_NE(a.error.find("Excellent"), std::string::npos);
  EXPECT_EQ(server.count(), 3);  // analysis + rating asked twice
}

TEST(Gemini, RotatesKeysAndDropsARefusedOne) {
  setenv("ERLVLM_TEST_KEYS", "key-AAAAAAAA,key-BBBBBBBB", 1);
  FakeVlm server([](const Recorded& r, int) {
    if (r.headers.at("x-goog-api-key") == "key-AAAAAAAA") return gemini_error(403, "PERMISSION_DENIED", "bad key");
    return r.has_image ? gemini_text("analysis") : gemini_text("Good");
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.api_key_env=ERLVLM_TEST_KEYS"}));
  auto answers = t->rate({one_frame(1), one_frame(2)});
  for (const auto& a : answers) EXPECT_TRUE(a.ok()) << a.error;
  int used_a = 0;
  for (const auto& r : server.requests()) used_a += r.headers.at("x-goog-api-key") == "key-AAAAAAAA";
  EXPECT_EQ(used_a, 1);  // disabled after its first 403
}

TEST(Gemini, A429CoolsItsKeyDownAndAnotherKeyGoesOnAtOnce) {
  setenv("ERLVLM_TEST_KEYS2", "key-AAAAAAAA,key-BBBBBBBB", 1);
  std::atomic<int> a_calls{0};
  FakeVlm server([&](const Recorded& r, int) {
    if (r.headers.at("x-goog-api-key") == "key-AAAAAAAA" && a_calls++ == 0)
      return gemini_error(429, "RESOURCE_EXHAUSTED", "quota", "2s", "GenerateRequestsPerMinute");
    return r.has_image ? gemini_text("analysis") : gemini_text("Good");
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.api_key_env=ERLVLM_TEST_KEYS2"}));
  auto start = std::chrono::steady_clock::now();
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 1.0);
  auto reqs = server.requests();
  EXPECT_EQ(reqs[0].headers.at("x-goog-api-key"), "key-AAAAAAAA");
  EXPECT_EQ(reqs[1].headers.at("x-goog-api-key"), "key-BBBBBBBB");  // the retry did not wait 2 s for A
}

TEST(Gemini, APerDayQuotaDisablesTheKeyAndFailsWhenNoneIsLeft) {
  FakeVlm server([](const Recorded&, int) {
    return gemini_error(429, "RESOURCE_EXHAUSTED", "quota", "10s", "GenerateRequestsPerDayPerProjectPerModel");
  });
  auto t = make_teacher(fast_config("gemini", server.url()));
  auto a = t->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::RateLimited) << a.error;
  EXPECT_EQ(server.count(), 1);
}

TEST(Gemini, ConcurrencyIsHonoured) {
  FakeVlm server([](const Recorded& r, int) {
    Reply rep = r.has_image ? gemini_text("analysis") : gemini_text("Good");
    rep.delay_s = 0.05;
    return rep;
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.concurrency=3"}));
  std::vector<Segment> segs;
  for (int i = 0; i < 9; ++i) segs.push_back(one_frame(i));
  auto answers = t->rate(segs);
  for (const auto& a : answers) EXPECT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(server.max_in_flight(), 3);
  EXPECT_EQ(server.count(), 18);
}

TEST(Gemini, StoreAnswersRepeatsFromDiskWithNoRequest) {
  std::string dir = temp_dir("gemini_store");
  FakeVlm server(two_stage("Good"));
  {
    auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.cache_dir=" + dir}));
    auto a = t->rate({one_frame(1)})[0];
    ASSERT_TRUE(a.ok());
    EXPECT_FALSE(a.cached);
  }
  EXPECT_EQ(server.count(), 2);
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.cache_dir=" + dir}));
  auto again = t->rate({one_frame(1)})[0];
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again.cached);
  EXPECT_FALSE(again.counted_against_budget);
  EXPECT_EQ(*again.rating, 2);
  EXPECT_EQ(again.analysis(), "The drawer handle is pulled out fully.");
  EXPECT_EQ(server.count(), 2);  // no request
  EXPECT_EQ(t->stats().cache_hits, 1);
  // Another image, another prompt or another model is a new query.
  t->rate({one_frame(2)});
  EXPECT_EQ(server.count(), 4);
  auto other = make_teacher(fast_config("gemini", server.url(),
                                        {"teacher.cache_dir=" + dir, "teacher.rating_model=other"}));
  other->rate({one_frame(1)});
  EXPECT_EQ(server.count(), 5);  // a new rating; the same analysis is reused from the store
  auto other_analysis = make_teacher(fast_config(
      "gemini", server.url(), {"teacher.cache_dir=" + dir, "teacher.analysis_model=other"}));
  other_analysis->rate({one_frame(1)});
  EXPECT_EQ(server.count(), 7);
  auto other_prompt = make_teacher(fast_config(
      "gemini", server.url(), {"teacher.cache_dir=" + dir, "teacher.prompt.analysis=Look at {task}."}));
  other_prompt->rate({one_frame(1)});
  EXPECT_EQ(server.count(), 9);
}

TEST(Gemini, FailuresAreNotCachedAndAreAskedAgainButAPaidAnalysisIsKept) {
  std::string dir = temp_dir("gemini_fail");
  std::atomic<bool> broken{true};
  FakeVlm server([&](const Recorded& r, int) {
    if (r.has_image) return gemini_text("analysis");
    return broken ? gemini_text("", "SAFETY") : gemini_text("Good");
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.cache_dir=" + dir}));
  EXPECT_EQ(t->rate({one_frame()})[0].failure, Failure::Blocked);
  EXPECT_EQ(server.count(), 2);
  broken = false;
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_FALSE(a.cached);
  EXPECT_EQ(a.analysis(), "analysis");
  EXPECT_EQ(server.count(), 3);  // only the rating stage asked again
  EXPECT_EQ(server.requests()[2].has_image, false);
  std::string log = read_file(dir + "/failures.jsonl");
  EXPECT_NE(log.find("\"failure\":\"blocked\""), std::string::npos) << log;
}

TEST(Gemini, BudgetRefusesQueriesPastIt) {
  FakeVlm server(two_stage("Good"));
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.budget=2"}));
  auto answers = t->rate({one_frame(1), one_frame(2), one_frame(3)});
  EXPECT_TRUE(answers[0].ok());
  EXPECT_TRUE(answers[1].ok());
  EXPECT_EQ(answers[2].failure, Failure::Budget);
  EXPECT_FALSE(answers[2].counted_against_budget);
  EXPECT_EQ(server.count(), 4);
  EXPECT_EQ(t->stats().budget_used, 2);
  // A resumed run with its budget already spent asks nothing.
  auto resumed = make_teacher(fast_config("gemini", server.url(), {"teacher.budget=2"}));
  resumed->restore_budget_used(2);
  EXPECT_EQ(resumed->rate({one_frame(4)})[0].failure, Failure::Budget);
  EXPECT_EQ(server.count(), 4);
}

TEST(Gemini, RequestsPerMinuteSpacesRequests) {
  FakeVlm server(two_stage("Good"));
  // 600 rpm = one request every 0.1 s: 4 requests take at least 0.3 s.
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.requests_per_minute=600"}));
  auto start = std::chrono::steady_clock::now();
  t->rate({one_frame(1), one_frame(2)});
  EXPECT_GE(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 0.29);
}

TEST(Gemini, TheKeyNeverAppearsInAnswersStoreOrErrors) {
  std::string dir = temp_dir("gemini_secret");
  // A hostile proxy that echoes the key in every answer and error.
  FakeVlm server([](const Recorded& r, int i) {
    std::string key = r.headers.count("x-goog-api-key") ? r.headers.at("x-goog-api-key") : "";
    if (i % 2 == 0 && i < 4) return gemini_error(400, "INVALID_ARGUMENT", "API key " + key + " is not valid");
    return r.has_image ? gemini_text("analysis " + key) : gemini_text("Good " + key);
  });
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.cache_dir=" + dir}));
  auto answers = t->rate({one_frame(1), one_frame(2), one_frame(3)});
  std::string all;
  for (const auto& a : answers) {
    all += a.error + a.label;
    for (const auto& s : a.stages) all += s.text;
  }
  EXPECT_NE(all.find("[redacted]"), std::string::npos);
  // An answer that holds the key is a failure, not an answer edited into something else.
  EXPECT_EQ(answers[1].failure, Failure::Malformed) << answers[1].error;
  EXPECT_NE(answers[1].error.find("holds the API key"), std::string::npos) << answers[1].error;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir))
    if (e.is_regular_file()) all += read_file(e.path().string());
  EXPECT_EQ(all.find(kSecret), std::string::npos);
}

TEST(Gemini, AMissingKeyIsAClearErrorBeforeAnyWork) {
  unsetenv("ERLVLM_NO_SUCH_KEY");
  auto cfg = fast_config("gemini", "http://127.0.0.1:9", {"teacher.api_key_env=ERLVLM_NO_SUCH_KEY"});
  try {
    make_teacher(cfg);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("ERLVLM_NO_SUCH_KEY"), std::string::npos) << e.what();
  }
}

TEST(Gemini, ABadTemplatePlaceholderIsAnErrorBeforeAnyWork) {
  auto cfg = fast_config("gemini", "http://127.0.0.1:9", {"teacher.prompt.rating=rate {taks} now"});
  EXPECT_THROW(make_teacher(cfg), Error);
}

TEST(Gemini, MultiFrameSegmentIsTiledWithActionsAndRatedPerTransition) {
  FakeVlm server([](const Recorded& r, int) {
    return r.has_image ? gemini_text("- Timestep 0 to 1: ...") : gemini_text("[\"Bad\", \"Average\", \"Good\"]");
  });
  auto t = make_teacher(fast_config("gemini", server.url()));
  Segment s;
  s.frames = {test_image(1), test_image(2), test_image(3), test_image(4)};
  s.actions = {"MoveAhead", "PickupObject", "LookDown"};
  auto a = t->rate({s})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(a.transition_ratings, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(*a.rating, 2);
  auto reqs = server.requests();
  std::string prompt = reqs[0].body["contents"][0]["parts"][1]["text"];
  EXPECT_NE(prompt.find("MoveAhead, PickupObject, LookDown"), std::string::npos);
  EXPECT_NE(prompt.find("contains 4 time steps"), std::string::npos);
  const auto& schema = reqs[1].body["generationConfig"]["responseSchema"];
  EXPECT_EQ(schema["type"], "ARRAY");
  EXPECT_EQ(schema["maxItems"], 3);
  std::string rating_prompt = reqs[1].body["contents"][0]["parts"][0]["text"];
  EXPECT_NE(rating_prompt.find("- Average: The task is partially completed"), std::string::npos);
}

TEST(Gemini, LastFrameModeRatesOnlyTheLastFrame) {
  FakeVlm server(two_stage("Good"));
  auto t = make_teacher(fast_config("gemini", server.url(), {"teacher.segment_mode=last_frame"}));
  Segment s;
  s.frames = {test_image(1), test_image(2), test_image(3)};
  auto a = t->rate({s})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_TRUE(a.transition_ratings.empty());
  auto reqs = server.requests();
  EXPECT_EQ(reqs[0].body["contents"][0]["parts"][0]["inlineData"]["data"],
            base64_encode(encode_png(test_image(3))));
  EXPECT_EQ(reqs[1].body["generationConfig"]["responseMimeType"], "text/x.enum");
}

TEST(Gemini, ComparePreferencesWithTwoImages) {
  FakeVlm server([](const Recorded& r, int) { return r.has_image ? gemini_text("Image 2 is closer.") : gemini_text("1"); });
  auto t = make_teacher(fast_config("gemini", server.url()));
  auto p = t->compare({one_frame(1)}, {one_frame(2)})[0];
  ASSERT_TRUE(p.ok()) << p.error;
  EXPECT_EQ(*p.preference, 1);
  auto reqs = server.requests();
  const auto& parts = reqs[0].body["contents"][0]["parts"];
  ASSERT_EQ(parts.size(), 5u);
  EXPECT_EQ(parts[0]["text"], "Consider the following two images:\nImage 1:");
  EXPECT_TRUE(parts[1].contains("inlineData"));
  EXPECT_EQ(parts[2]["text"], "Image 2:");
  EXPECT_TRUE(parts[3].contains("inlineData"));
  EXPECT_EQ(reqs[1].body["generationConfig"]["responseSchema"]["enum"], json::array({"0", "1", "-1"}));
}

}  // namespace
}  // namespace erlvlm::teacher

namespace erlvlm::teacher {
namespace {

using namespace testing;

// The public endpoints are https: the same client against a local TLS server with a self-signed
// certificate for 127.0.0.1, trusted through teacher.ca_cert_file.
TEST(Gemini, WorksOverHttps) {
  std::string dir = temp_dir("tls");
  std::string cmd = "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=127.0.0.1 "
                    "-addext subjectAltName=IP:127.0.0.1 -keyout " + dir + "/key.pem -out " + dir +
                    "/cert.pem >/dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0) GTEST_SKIP() << "openssl command not available";
  httplib::SSLServer server((dir + "/cert.pem").c_str(), (dir + "/key.pem").c_str());
  ASSERT_TRUE(server.is_valid());
  std::atomic<int> calls{0};
  server.Post(".*", [&](const httplib::Request& req, httplib::Response& res) {
    ++calls;
    bool image = req.body.find("inlineData") != std::string::npos;
    res.set_content(image ? gemini_text("analysis").body : gemini_text("Good").body, "application/json");
  });
  int port = server.bind_to_any_port("127.0.0.1");
  std::thread th([&] { server.listen_after_bind(); });
  while (!server.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  std::string url = "https://127.0.0.1:" + std::to_string(port);
  auto a = make_teacher(fast_config("gemini", url, {"teacher.ca_cert_file=" + dir + "/cert.pem"}))->rate({one_frame()})[0];
  EXPECT_TRUE(a.ok()) << a.error;
  // Without trusting the certificate the query fails (as a transport failure, not a rating).
  auto b = make_teacher(fast_config("gemini", url, {"teacher.max_retries=0"}))->rate({one_frame()})[0];
  EXPECT_EQ(b.failure, Failure::Transport) << b.error;
  server.stop();
  th.join();
  EXPECT_EQ(calls, 2);
}

}  // namespace
}  // namespace erlvlm::teacher

// The openai teacher against a local server speaking /v1/chat/completions.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "erlvlm/core/error.h"
#include "erlvlm/teacher/client.h"
#include "erlvlm/teacher/store.h"
#include "fake_vlm.h"
#include "helpers.h"

namespace erlvlm::teacher {
namespace {

using namespace testing;
using nlohmann::json;

FakeVlm::Handler answers(std::string rating) {
  return [rating](const Recorded& r, int) {
    return r.has_image ? openai_text("The drawer is open.") : openai_text(rating);
  };
}

TEST(OpenAi, RequestBodiesAndParsing) {
  FakeVlm server(answers("{\"rating\": \"Average\"}"));
  auto t = make_teacher(fast_config("openai", server.url() + "/v1", {"teacher.seed=7"}));
  EXPECT_EQ(t->name(), "openai:test-vlm");
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(*a.rating, 1);
  auto reqs = server.requests();
  ASSERT_EQ(reqs.size(), 2u);
  EXPECT_EQ(reqs[0].path, "/v1/chat/completions");
  EXPECT_EQ(reqs[0].headers["authorization"], std::string("Bearer ") + kSecret);
  const auto& b = reqs[0].body;
  EXPECT_EQ(b["model"], "test-vlm");
  EXPECT_EQ(b["temperature"], 0.0);
  EXPECT_EQ(b["seed"], 7);
  EXPECT_EQ(b["max_tokens"], 1024);  // auto: max_tokens to a server that is not OpenAI's
  EXPECT_FALSE(b.contains("reasoning_effort"));  // sent only when set
  const auto& content = b["messages"][0]["content"];
  EXPECT_EQ(content[0]["type"], "image_url");
  EXPECT_EQ(content[0]["image_url"]["url"],
            "data:image/png;base64," + base64_encode(encode_png(test_image())));
  EXPECT_NE(content[1]["text"].get<std::string>().find("The drawer is opened."), std::string::npos);
  EXPECT_FALSE(b.contains("response_format"));
  const auto& rf = reqs[1].body["response_format"];
  EXPECT_EQ(rf["type"], "json_schema");
  EXPECT_EQ(rf["json_schema"]["schema"]["properties"]["rating"]["enum"], json::array({"Bad", "Average", "Good"}));
  EXPECT_EQ(a.input_tokens, 500);
  FakeVlm reasoning(answers("Good"));
  make_teacher(fast_config("openai", reasoning.url(), {"teacher.max_tokens_field=max_completion_tokens"}))
      ->rate({one_frame()});
  EXPECT_EQ(reasoning.requests()[0].body["max_completion_tokens"], 1024);
  EXPECT_FALSE(reasoning.requests()[0].body.contains("max_tokens"));
}

TEST(OpenAi, BaseUrlWithoutPathGetsV1AndNoKeyMeansNoAuthHeader) {
  FakeVlm server(answers("Good"));
  unsetenv("ERLVLM_NO_SUCH_KEY");
  auto t = make_teacher(fast_config("openai", server.url(), {"teacher.api_key_env=ERLVLM_NO_SUCH_KEY"}));
  ASSERT_TRUE(t->rate({one_frame()})[0].ok());
  auto reqs = server.requests();
  EXPECT_EQ(reqs[0].path, "/v1/chat/completions");
  EXPECT_EQ(reqs[0].headers.count("authorization"), 0u);
}

TEST(OpenAi, RobustParserReadsFreeText) {
  for (const auto& [text, want] : std::vector<std::pair<std::string, int>>{
           {"Rating: Good", 2}, {"**good**", 2}, {"Bad.", 0}, {"I would rate it \"Average\".", 1}}) {
    FakeVlm server(answers(text));
    auto t = make_teacher(fast_config("openai", server.url(), {"teacher.constrained_output=none"}));
    auto a = t->rate({one_frame()})[0];
    ASSERT_TRUE(a.ok()) << text << ": " << a.error;
    EXPECT_EQ(*a.rating, want) << text;
    EXPECT_FALSE(server.requests()[1].body.contains("response_format"));
  }
}

TEST(OpenAi, FallsBackToFreeTextWhenTheServerRefusesConstrainedOutput) {
  FakeVlm server([](const Recorded& r, int) {
    if (r.body.contains("response_format")) return openai_error(400, "response_format is not supported");
    return r.has_image ? openai_text("analysis") : openai_text("Rating: Bad");
  });
  auto t = make_teacher(fast_config("openai", server.url()));
  ::testing::internal::CaptureStderr();
  auto a = t->rate({one_frame(1), one_frame(2)});
  std::string log = ::testing::internal::GetCapturedStderr();
  ASSERT_TRUE(a[0].ok()) << a[0].error;
  ASSERT_TRUE(a[1].ok()) << a[1].error;
  EXPECT_EQ(server.count(), 5);  // one refused request, then unconstrained for the rest of the run
  EXPECT_NE(log.find("refuses constraint for test-vlm; asking for the rating as free text"), std::string::npos)
      << log;
  EXPECT_EQ(log.find("erlvlm: teacher:"), log.rfind("erlvlm: teacher:")) << log;  // one line
  EXPECT_EQ(a[1].stages[1].sent.find("response_format"), std::string::npos) << a[1].stages[1].sent;
}

TEST(OpenAi, GuidedChoiceAndStructuredOutputsFields) {
  FakeVlm server(answers("Good"));
  make_teacher(fast_config("openai", server.url(), {"teacher.constrained_output=guided_choice"}))->rate({one_frame()});
  EXPECT_EQ(server.requests()[1].body["guided_choice"], json::array({"Bad", "Average", "Good"}));
  FakeVlm server2(answers("Good"));
  make_teacher(fast_config("openai", server2.url(), {"teacher.constrained_output=structured_outputs"}))
      ->rate({one_frame()});
  EXPECT_EQ(server2.requests()[1].body["structured_outputs"]["choice"], json::array({"Bad", "Average", "Good"}));
}

TEST(OpenAi, HonoursRetryAfterHeaderOn429) {
  FakeVlm server([](const Recorded& r, int i) {
    if (i == 0) {
      Reply e = openai_error(429, "slow down", "rate_limit_exceeded");
      e.headers["retry-after-ms"] = "250";
      return e;
    }
    return r.has_image ? openai_text("analysis") : openai_text("Good");
  });
  auto t = make_teacher(fast_config("openai", server.url()));
  auto start = std::chrono::steady_clock::now();
  auto a = t->rate({one_frame()})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_GE(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 0.25);
}

TEST(OpenAi, InsufficientQuotaAndVllmStyleErrorsAreFailures) {
  FakeVlm server([](const Recorded&, int) { return openai_error(429, "billing", "insufficient_quota"); });
  auto a = make_teacher(fast_config("openai", server.url()))->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::RateLimited);
  EXPECT_EQ(server.count(), 1);
  FakeVlm vllm([](const Recorded&, int) {
    return json_reply({{"object", "error"}, {"message", "model not found"}, {"type", "NotFoundError"}, {"code", 404}}, 404);
  });
  auto b = make_teacher(fast_config("openai", vllm.url()))->rate({one_frame()})[0];
  EXPECT_EQ(b.failure, Failure::BadRequest);
  EXPECT_NE(b.error.find("model not found"), std::string::npos);
  EXPECT_EQ(vllm.count(), 1);
}

TEST(OpenAi, RefusalNullContentAndLengthAreFailures) {
  FakeVlm refusal([](const Recorded&, int) {
    return json_reply({{"choices", {{{"message", {{"role", "assistant"}, {"content", nullptr}, {"refusal", "no"}}},
                                     {"finish_reason", "stop"}}}}});
  });
  EXPECT_EQ(make_teacher(fast_config("openai", refusal.url()))->rate({one_frame()})[0].failure, Failure::Blocked);
  FakeVlm filter([](const Recorded&, int) { return openai_text("", "content_filter"); });
  EXPECT_EQ(make_teacher(fast_config("openai", filter.url()))->rate({one_frame()})[0].failure, Failure::Blocked);
  FakeVlm cut([](const Recorded&, int) { return openai_text("The drawer", "length"); });
  EXPECT_EQ(make_teacher(fast_config("openai", cut.url()))->rate({one_frame()})[0].failure, Failure::Truncated);
}

TEST(OpenAi, SegmentListParsedFromFreeText) {
  FakeVlm server(answers("Ratings: [Bad, Bad, Good]"));
  auto t = make_teacher(fast_config("openai", server.url()));
  Segment s;
  s.frames = {test_image(1), test_image(2), test_image(3), test_image(4)};
  s.actions = {"a", "b", "c"};
  auto a = t->rate({s})[0];
  ASSERT_TRUE(a.ok()) << a.error;
  EXPECT_EQ(a.transition_ratings, (std::vector<int>{0, 0, 2}));
  auto reqs = server.requests();
  const auto& schema = reqs[1].body["response_format"]["json_schema"]["schema"];
  EXPECT_EQ(schema["properties"]["ratings"]["maxItems"], 3);
}

TEST(OpenAi, AWrongNumberOfSegmentRatingsIsAFailure) {
  FakeVlm server(answers("[Bad, Good]"));
  auto a = make_teacher(fast_config("openai", server.url(), {"teacher.parse_retries=0"}))
               ->rate({Segment{{test_image(1), test_image(2), test_image(3), test_image(4)}, {}, {}, {}, {}}})[0];
  EXPECT_EQ(a.failure, Failure::OutOfScale);
  EXPECT_NE(a.error.find("expected 3 ratings"), std::string::npos) << a.error;
}

// A server that answers as OpenAI's API does for a reasoning model (o-series, GPT-5): 400 with
// error.param and error.code for max_tokens and for any temperature but the default.
Reply reasoning_model(const Recorded& r, bool refuse_both_caps = false) {
  const json& b = r.body;
  if (b.contains("max_tokens"))
    return openai_error(400, "Unsupported parameter: 'max_tokens' is not supported with this model. Use "
                        "'max_completion_tokens' instead.", "unsupported_parameter", "max_tokens");
  if (refuse_both_caps && b.contains("max_completion_tokens"))
    return openai_error(400, "Unsupported parameter: 'max_completion_tokens' is not supported with this model.",
                        "unsupported_parameter", "max_completion_tokens");
  if (b.contains("temperature") && b["temperature"] != 1)
    return openai_error(400, "Unsupported value: 'temperature' does not support 0 with this model. Only the "
                        "default (1) value is supported.", "unsupported_value", "temperature");
  return r.has_image ? openai_text("The drawer is open.", "stop", 64) : openai_text("{\"rating\": \"Good\"}", "stop", 64);
}

int count(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

TEST(OpenAi, AReasoningModelsRefusedFieldsAreRenamedAndDroppedOnceForTheRun) {
  std::string dir = temp_dir("openai_reasoning");
  FakeVlm server([](const Recorded& r, int) { return reasoning_model(r); });
  auto config = fast_config("openai", server.url(), {"teacher.cache_dir=" + dir, "teacher.reasoning_effort=low"});
  ::testing::internal::CaptureStderr();
  auto t = make_teacher(config);
  auto a = t->rate({one_frame(1), one_frame(2)});
  std::string log = ::testing::internal::GetCapturedStderr();
  for (const auto& x : a) {
    ASSERT_TRUE(x.ok()) << x.error;
    EXPECT_EQ(*x.rating, 2);
  }
  auto reqs = server.requests();
  // The first request refused for max_tokens, the second for temperature; then every stage of
  // both segments in the form the model takes, with no more refusals.
  ASSERT_EQ(reqs.size(), 6u);
  EXPECT_EQ(reqs[0].body["max_tokens"], 1024);
  EXPECT_EQ(reqs[1].body["max_completion_tokens"], 1024);
  EXPECT_TRUE(reqs[1].body.contains("temperature"));
  for (size_t i = 2; i < reqs.size(); ++i) {
    EXPECT_FALSE(reqs[i].body.contains("max_tokens")) << i;
    EXPECT_EQ(reqs[i].body["max_completion_tokens"], 1024) << i;
    EXPECT_FALSE(reqs[i].body.contains("temperature")) << i;
    EXPECT_EQ(reqs[i].body["seed"], 0) << i;
    EXPECT_EQ(reqs[i].body["reasoning_effort"], "low") << i;
  }
  EXPECT_EQ(count(log, "refuses max_tokens for test-vlm; sending max_completion_tokens"), 1) << log;
  EXPECT_EQ(count(log, "refuses temperature for test-vlm"), 1) << log;
  EXPECT_EQ(count(log, "erlvlm: teacher:"), 2) << log;
  // Reasoning tokens are output tokens, counted per answer and in the teacher's totals.
  EXPECT_EQ(a[0].reasoning_tokens, 2 * 64);
  EXPECT_EQ(a[0].output_tokens, 2 * (5 + 64));
  EXPECT_EQ(a[0].stages[0].reasoning_tokens, 64);
  EXPECT_EQ(t->stats().reasoning_tokens, 4 * 64);
  EXPECT_EQ(t->stats().output_tokens, 4 * (5 + 64));
  // The stored answer records what each stage was sent.
  auto entry = AnswerStore(dir).get(a[0].key);
  ASSERT_TRUE(entry.has_value());
  for (const auto& stage : (*entry)["stages"]) {
    const json& sent = stage["sent"];
    EXPECT_EQ(sent["max_completion_tokens"], 1024) << sent;
    EXPECT_FALSE(sent.contains("max_tokens")) << sent;
    EXPECT_FALSE(sent.contains("temperature")) << sent;
    EXPECT_FALSE(sent.contains("messages")) << sent;
    EXPECT_EQ(sent["reasoning_effort"], "low") << sent;
    EXPECT_EQ(stage["reasoning_tokens"], 64);
  }
  EXPECT_EQ((*entry)["reasoning_tokens"], 2 * 64);
  // The key holds the settings asked for, which this model always answers in the same form: a
  // second run finds the answers without a request (not even a refused one).
  auto again = make_teacher(config)->rate({one_frame(1)})[0];
  EXPECT_TRUE(again.cached);
  EXPECT_EQ(server.count(), 6);
  EXPECT_EQ(again.stages[0].sent, a[0].stages[0].sent);
}

TEST(OpenAi, AServerRefusingBothCapFieldsGivesOneClearFailureNotALoop) {
  FakeVlm server([](const Recorded& r, int) { return reasoning_model(r, true); });
  ::testing::internal::CaptureStderr();
  auto a = make_teacher(fast_config("openai", server.url()))->rate({one_frame(1), one_frame(2)});
  ::testing::internal::GetCapturedStderr();
  for (const auto& x : a) {
    EXPECT_EQ(x.failure, Failure::BadRequest);
    EXPECT_NE(x.error.find("the server refuses both max_tokens and max_completion_tokens"), std::string::npos)
        << x.error;
  }
  EXPECT_EQ(server.count(), 3);  // max_tokens, then max_completion_tokens; the second segment asks once
}

TEST(OpenAi, AnExplicitCapFieldIsSentAsSetAndAProxysMessageIsRead) {
  FakeVlm server([](const Recorded& r, int) { return reasoning_model(r); });
  auto a = make_teacher(fast_config("openai", server.url(), {"teacher.max_tokens_field=max_tokens"}))
               ->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::BadRequest);
  EXPECT_NE(a.error.find("teacher.max_tokens_field=max_tokens is sent as set"), std::string::npos) << a.error;
  EXPECT_EQ(server.count(), 1);
  // A proxy that keeps only the message (no param, its own code) is understood all the same.
  FakeVlm proxy([](const Recorded& r, int) {
    if (r.body.contains("max_tokens"))
      return openai_error(400, "Unsupported parameter: 'max_tokens' is not supported with this model. Use "
                          "'max_completion_tokens' instead.", "invalid_request_body");
    return r.has_image ? openai_text("analysis") : openai_text("Good");
  });
  ::testing::internal::CaptureStderr();
  auto b = make_teacher(fast_config("openai", proxy.url()))->rate({one_frame()})[0];
  ::testing::internal::GetCapturedStderr();
  ASSERT_TRUE(b.ok()) << b.error;
  EXPECT_EQ(proxy.count(), 3);
  EXPECT_EQ(proxy.requests()[2].body["max_completion_tokens"], 1024);
}

TEST(OpenAi, AutoSendsMaxCompletionTokensToOpenAisOwnEndpointOnly) {
  EXPECT_EQ(max_tokens_field("auto", parse_base_url("https://api.openai.com/v1", "t")), "max_completion_tokens");
  EXPECT_EQ(max_tokens_field("auto", parse_base_url("https://API.OpenAI.com:443/v1", "t")), "max_completion_tokens");
  EXPECT_EQ(max_tokens_field("auto", parse_base_url("http://localhost:8000/v1", "t")), "max_tokens");
  EXPECT_EQ(max_tokens_field("auto", parse_base_url("https://api.openai.com.example.org/v1", "t")), "max_tokens");
  EXPECT_EQ(max_tokens_field("max_completion_tokens", parse_base_url("http://localhost:8000", "t")),
            "max_completion_tokens");
  EXPECT_EQ(max_tokens_field("max_tokens", parse_base_url("https://api.openai.com/v1", "t")), "max_tokens");
}

// The store keys of the first store version, for fixed queries: answers stored then stay
// reachable. The name of the cap field is not a generation setting (it leaves the key alone);
// a new setting changes the key only when set.
TEST(Store, KeysOfEarlierVersionsStayValid) {
  auto key_of = [](const std::string& kind, std::vector<std::string> extra) {
    extra.push_back("teacher.max_retries=0");
    auto t = make_teacher(fast_config(kind, "http://127.0.0.1:9", extra));  // nothing listens: keys only
    Segment multi;
    multi.frames = {test_image(1), test_image(2), test_image(3)};
    multi.actions = {"a", "b"};
    return std::vector<std::string>{t->rate({one_frame(0)})[0].key, t->rate({multi})[0].key,
                                    t->compare({one_frame(4)}, {one_frame(5)})[0].key};
  };
  const std::vector<std::string> openai = {
      "53853ee50c568a42ff0ce2846e55861277857260d335c01710b8732d435dedb0",
      "7946f759cd25922e211fd73889b1658028c94f77ad4f97bc89a653a2d3946caf",
      "2024c8c6dc3df95ea67ec68294a934625530623355e1b3c8ea0ab227f415cdfb"};
  EXPECT_EQ(key_of("openai", {}), openai);
  EXPECT_EQ(key_of("openai", {"teacher.max_tokens_field=max_completion_tokens"}), openai);
  EXPECT_EQ(key_of("gemini", {}),
            (std::vector<std::string>{"d03e90a58e69bc24fce16fc98fd7d8f261ca82f907ff75396ddf3f7ebbe4a506",
                                      "04a6dd625b457f56ae799633abfa8fd0e90b9ef61e4f872c82dafc9e8bce493b",
                                      "ad32e92585bf3aa28f29938e8c90af431be846b15d4645929386d2c24bf8ed28"}));
  EXPECT_NE(key_of("openai", {"teacher.reasoning_effort=low"})[0], openai[0]);
  EXPECT_NE(key_of("gemini", {"teacher.analysis_thinking_level=low"})[0],
            "d03e90a58e69bc24fce16fc98fd7d8f261ca82f907ff75396ddf3f7ebbe4a506");
}

TEST(OpenAi, ModelIsRequired) {
  auto cfg = fast_config("openai", "http://127.0.0.1:9", {"teacher.model="});
  EXPECT_THROW(make_teacher(cfg), Error);
}

TEST(OpenAi, ConnectionRefusedIsATransportFailure) {
  // A port that was free a moment ago: bound, never listened on, closed.
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  int port = ntohs(addr.sin_port);
  ::close(fd);
  auto a = make_teacher(fast_config("openai", "http://127.0.0.1:" + std::to_string(port), {"teacher.max_retries=1"}))
               ->rate({one_frame()})[0];
  EXPECT_EQ(a.failure, Failure::Transport) << a.error;
}

}  // namespace
}  // namespace erlvlm::teacher

// The openai teacher against a local server speaking /v1/chat/completions.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "erlvlm/core/error.h"
#include "erlvlm/teacher/client.h"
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
  EXPECT_EQ(b["max_tokens"], 1024);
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
  auto a = t->rate({one_frame(1), one_frame(2)});
  ASSERT_TRUE(a[0].ok()) << a[0].error;
  ASSERT_TRUE(a[1].ok()) << a[1].error;
  EXPECT_EQ(server.count(), 5);  // one refused request, then unconstrained for the rest of the run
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

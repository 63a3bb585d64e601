#include "erlvlm/core/config.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>

#include "erlvlm/core/error.h"

namespace erlvlm {
namespace {

ConfigSchema schema() {
  ConfigSchema s;
  s.add_int("epochs", 10, "passes")
      .add_double("reward_lr", 3e-4, "learning rate")
      .add_bool("batch_stratify", true, "stratified batches")
      .add_string("reward_loss", "mae", "loss", {"mae", "ce", "ce-ls"})
      .add_string("teacher.base_url", "", "endpoint")
      .add_string_list("labels", {"Bad", "Average", "Good"}, "rating labels")
      .add_double_list("teacher.noise", {}, "confusion");
  return s;
}

std::string write_temp(const std::string& name, const std::string& text) {
  auto dir = std::filesystem::temp_directory_path() / "erlvlm_config_test";
  std::filesystem::create_directories(dir);
  auto p = dir / name;
  std::ofstream(p) << text;
  return p.string();
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Config, DefaultsThenFilesThenOverrides) {
  auto a = write_temp("a.yaml", "epochs: 3\nteacher:\n  base_url: http://a\n");
  auto b = write_temp("b.yaml", "epochs: 5\n");
  Config c = Config::resolve(schema(), {a, b}, {"reward_lr=0.001", "labels=[Low, High]"});
  EXPECT_EQ(c.get_int("epochs"), 5);
  EXPECT_EQ(c.get_string("teacher.base_url"), "http://a");
  EXPECT_DOUBLE_EQ(c.get_double("reward_lr"), 0.001);
  EXPECT_EQ(c.get_string_list("labels"), (std::vector<std::string>{"Low", "High"}));
  EXPECT_TRUE(c.get_bool("batch_stratify"));
  EXPECT_TRUE(c.is_set("epochs"));
  EXPECT_FALSE(c.is_set("batch_stratify"));
}

TEST(Config, DottedOverrideOfNestedKey) {
  Config c = Config::resolve(schema(), {}, {"teacher.base_url=http://localhost:8080/v1"});
  EXPECT_EQ(c.get_string("teacher.base_url"), "http://localhost:8080/v1");
}

TEST(Config, UnknownKeyIsNamedWithSuggestion) {
  auto msg = error_of([] { Config::resolve(schema(), {}, {"epoch=3"}); });
  EXPECT_NE(msg.find("unknown config key 'epoch'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("did you mean 'epochs'"), std::string::npos) << msg;
  auto f = write_temp("bad.yaml", "epochs: 2\nteacher:\n  base_ur: x\n");
  msg = error_of([&] { Config::resolve(schema(), {f}, {}); });
  EXPECT_NE(msg.find("bad.yaml:3"), std::string::npos) << msg;
  EXPECT_NE(msg.find("teacher.base_ur"), std::string::npos) << msg;
}

TEST(Config, WrongTypeIsNamed) {
  auto msg = error_of([] { Config::resolve(schema(), {}, {"epochs=three"}); });
  EXPECT_NE(msg.find("'epochs' expects a int"), std::string::npos) << msg;
  msg = error_of([] { Config::resolve(schema(), {}, {"epochs=2.5"}); });
  EXPECT_NE(msg.find("'epochs'"), std::string::npos) << msg;
  msg = error_of([] { Config::resolve(schema(), {}, {"batch_stratify=maybe"}); });
  EXPECT_NE(msg.find("'batch_stratify' expects a bool"), std::string::npos) << msg;
  msg = error_of([] { Config::resolve(schema(), {}, {"reward_loss=mse"}); });
  EXPECT_NE(msg.find("must be one of mae|ce|ce-ls"), std::string::npos) << msg;
  msg = error_of([] { Config::resolve(schema(), {}, {"labels=Bad"}); });
  EXPECT_NE(msg.find("'labels' expects a list of strings"), std::string::npos) << msg;
  msg = error_of([] { Config::resolve(schema(), {}, {"noequals"}); });
  EXPECT_NE(msg.find("key=value"), std::string::npos) << msg;
}

TEST(Config, IntegralScientificNotationIsAnInt) {
  Config c = Config::resolve(schema(), {}, {"epochs=1e6"});
  EXPECT_EQ(c.get_int("epochs"), 1000000);
}

TEST(Config, MalformedYamlNamesFileAndLine) {
  auto f = write_temp("broken.yaml", "epochs: 2\nlabels: [a, b\n");
  auto msg = error_of([&] { Config::resolve(schema(), {f}, {}); });
  EXPECT_NE(msg.find("broken.yaml"), std::string::npos) << msg;
  EXPECT_NE(msg.find("malformed YAML"), std::string::npos) << msg;
  msg = error_of([&] { Config::resolve(schema(), {"/nonexistent/x.yaml"}, {}); });
  EXPECT_NE(msg.find("config file not found: /nonexistent/x.yaml"), std::string::npos) << msg;
}

TEST(Config, ExtendsInheritsAPreset) {
  write_temp("base.yaml", "epochs: 7\nreward_loss: ce\n");
  auto child = write_temp("child.yaml", "extends: base.yaml\nreward_loss: ce-ls\n");
  Config c = Config::resolve(schema(), {child}, {});
  EXPECT_EQ(c.get_int("epochs"), 7);
  EXPECT_EQ(c.get_string("reward_loss"), "ce-ls");
}

TEST(Config, WrittenOutReadsBackEqual) {
  Config c = Config::resolve(schema(), {},
                             {"epochs=4", "reward_lr=0.1", "teacher.noise=[0.9, 0.05, 0.05]",
                              "teacher.base_url=http://x:1/v1", "labels=[true, '1', Good]"});
  auto f = write_temp("resolved.yaml", c.to_yaml());
  Config back = Config::resolve(schema(), {f}, {});
  EXPECT_TRUE(back == c) << c.to_yaml() << "\n---\n" << back.to_yaml();
  EXPECT_DOUBLE_EQ(back.get_double("reward_lr"), 0.1);
  EXPECT_EQ(back.get_double_list("teacher.noise").size(), 3u);
}

}  // namespace
}  // namespace erlvlm

#include "../common/error_of.h"
#include "erlvlm/core/config.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>

#include <yaml-cpp/yaml.h>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "fuzz_mutator.h"
#include "hostile_input.h"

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

using erlvlm::testing::error_of;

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
  EXPECT_NE(msg.find("/nonexistent/x.yaml: config file not found"), std::string::npos) << msg;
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

using hostile::expect_error_quickly;
using hostile::fresh_dir;

std::string write_in(const std::string& dir, const std::string& name, const std::string& text) {
  std::ofstream(dir + "/" + name) << text;
  return dir + "/" + name;
}

TEST(Config, ExtendsCyclesAndDeepChainsAreRefused) {
  auto dir = fresh_dir("config_cycles");
  auto self = write_in(dir, "self.yaml", "extends: self.yaml\nepochs: 2\n");
  expect_error_quickly([&] { Config::resolve(schema(), {self}, {}); }, {"self.yaml:1", "cycle"});
  auto a = write_in(dir, "a.yaml", "epochs: 2\nextends: b.yaml\n");
  write_in(dir, "b.yaml", "extends: ./a.yaml\n");
  expect_error_quickly([&] { Config::resolve(schema(), {a}, {}); },
                       {"b.yaml:1", "cycle: " + a + " -> " + dir + "/b.yaml -> " + dir + "/./a.yaml"});
  for (int i = 0; i < 40; ++i)
    write_in(dir, "chain" + std::to_string(i) + ".yaml", "extends: chain" + std::to_string(i + 1) + ".yaml\n");
  write_in(dir, "chain40.yaml", "epochs: 1\n");
  expect_error_quickly([&] { Config::resolve(schema(), {dir + "/chain0.yaml"}, {}); },
                       {"chain15.yaml:1", "deeper than 16 files"});
  // A chain within the bound is fine.
  Config c = Config::resolve(schema(), {dir + "/chain30.yaml"}, {});
  EXPECT_EQ(c.get_int("epochs"), 1);
}

TEST(Config, ExtendsMustNameAFileThatExists) {
  auto dir = fresh_dir("config_extends");
  auto missing = write_in(dir, "missing.yaml", "epochs: 2\nextends: nothere.yaml\n");
  expect_error_quickly([&] { Config::resolve(schema(), {missing}, {}); },
                       {"missing.yaml:2: 'extends': " + dir + "/nothere.yaml: config file not found"});
  auto list = write_in(dir, "list.yaml", "extends: [a.yaml, b.yaml]\n");
  expect_error_quickly([&] { Config::resolve(schema(), {list}, {}); }, {"list.yaml:1", "must name one YAML file"});
  auto to_dir = write_in(dir, "todir.yaml", "extends: .\n");
  expect_error_quickly([&] { Config::resolve(schema(), {to_dir}, {}); }, {"todir.yaml:1", "directory"});
}

TEST(Config, FifosAndDirectoriesAreRefusedWithoutBlocking) {
  auto dir = fresh_dir("config_kinds");
  auto fifo = hostile::make_fifo(dir + "/fifo.yaml");
  expect_error_quickly([&] { Config::resolve(schema(), {fifo}, {}); }, {fifo, "config file is a FIFO"});
  expect_error_quickly([&] { Config::resolve(schema(), {dir}, {}); }, {dir, "directory"});
  auto huge = dir + "/huge.yaml";
  std::ofstream(huge).close();
  std::filesystem::resize_file(huge, kMaxConfigFileBytes + 1);
  expect_error_quickly([&] { Config::resolve(schema(), {huge}, {}); }, {huge, "over the limit of 4 MiB"});
}

// 2^depth paths through nested aliases of maps, in a file of a few hundred bytes.
std::string alias_bomb(int depth) {
  std::string text = "l0: &l0 {}\n";
  for (int i = 1; i <= depth; ++i) {
    std::string prev = "*l" + std::to_string(i - 1);
    text += "l" + std::to_string(i) + ": &l" + std::to_string(i) + " {a: " + prev + ", b: " + prev + "}\n";
  }
  return text;
}

TEST(Config, AliasBombIsRefused) {
  auto dir = fresh_dir("config_bomb");
  auto bomb = write_in(dir, "bomb.yaml", alias_bomb(40));
  expect_error_quickly([&] { Config::resolve(schema(), {bomb}, {}); }, {bomb, "too many nodes (alias expansion?)"});
  expect_error_quickly([] { parse_yaml(alias_bomb(40), "text"); }, {"text: too many nodes"});
  // Aliases that expand to little are fine.
  EXPECT_EQ(parse_yaml(alias_bomb(5), "small")["l5"]["a"]["b"].size(), 2u);
}

TEST(Config, DeepNestingIsAnErrorNotACrash) {
  std::string deep(100000, '[');
  expect_error_quickly([&] { Config(schema()).apply_yaml_text(deep, "deep.yaml"); }, {"deep.yaml", "malformed YAML"});
  std::string maps;
  for (int i = 0; i < 100000; ++i) maps += "{a: ";
  expect_error_quickly([&] { Config(schema()).apply_yaml_text(maps, "maps.yaml"); }, {"maps.yaml"});
}

TEST(Config, UnknownMapsAreRefusedAndKnownGroupsMayBeEmpty) {
  Config c(schema());
  expect_error_quickly([&] { c.apply_yaml_text("foo: {}\n", "f.yaml"); }, {"f.yaml:1", "unknown config key 'foo'"});
  expect_error_quickly([&] { c.apply_yaml_text("teacher:\n  foo: {}\n", "f.yaml"); },
                       {"f.yaml:2", "unknown config key 'teacher.foo'"});
  expect_error_quickly([&] { c.apply_yaml_text("epoch: {a: 1}\n", "f.yaml"); },
                       {"unknown config key 'epoch'", "did you mean 'epochs'"});
  expect_error_quickly([&] { c.apply_override("foo={}"); }, {"unknown config key 'foo'"});
  // "teach" is a prefix of "teacher.base_url" as text, not as a group.
  expect_error_quickly([&] { c.apply_yaml_text("teach: {}\n", "f.yaml"); }, {"unknown config key 'teach'"});
  c.apply_yaml_text("teacher: {}\n", "f.yaml");
  c.apply_yaml_text("teacher: {base_url: http://b}\n", "f.yaml");
  EXPECT_EQ(c.get_string("teacher.base_url"), "http://b");
}

TEST(Config, KeysGivenTwiceOrNotPlainAreRefused) {
  Config c(schema());
  expect_error_quickly([&] { c.apply_yaml_text("epochs: 1\nepochs: 2\n", "d.yaml"); },
                       {"d.yaml:2", "'epochs' given twice"});
  expect_error_quickly([&] { c.apply_yaml_text("teacher.base_url: a\nteacher: {base_url: b}\n", "d.yaml"); },
                       {"d.yaml:2", "'teacher.base_url' given twice"});
  expect_error_quickly([&] { c.apply_yaml_text("[a, b]: 1\n", "k.yaml"); }, {"k.yaml:1", "plain name"});
  expect_error_quickly([&] { c.apply_yaml_text("extends: a.yaml\nextends: b.yaml\n", "e.yaml"); },
                       {"e.yaml:2", "'extends' given twice"});
  // Each file may set a key again: later files override earlier ones.
  c.apply_yaml_text("epochs: 1\n", "one.yaml");
  c.apply_yaml_text("epochs: 2\n", "two.yaml");
  EXPECT_EQ(c.get_int("epochs"), 2);
}

TEST(YamlFile, LoadsThroughTheRegularFileReader) {
  auto dir = fresh_dir("yaml_file");
  auto ok = write_in(dir, "ok.yaml", "num_ratings: 3\n");
  EXPECT_EQ(load_yaml_file(ok)["num_ratings"].as<int>(), 3);
  auto bad = write_in(dir, "bad.yaml", "a: [1,\n");
  expect_error_quickly([&] { load_yaml_file(bad); }, {bad, "malformed YAML"});
  expect_error_quickly([&] { load_yaml_file(dir, "dataset info"); }, {dir + ": dataset info is a directory"});
}

// Deterministic fuzzing: each mutation of a valid config must parse or throw erlvlm::Error,
// never crash or throw anything else.
TEST(Fuzz, MutatedYamlConfigsParseOrThrowError) {
  const std::string valid =
      "epochs: 3\nreward_lr: 1e-3\nbatch_stratify: no\nreward_loss: ce\n"
      "teacher:\n  base_url: &u http://x:1/v1\n  noise: [0.9, 0.1]\n"
      "labels: [*u, 'Good']\n";
  Config(schema()).apply_yaml_text(valid, "valid");  // the seed itself is accepted
  fuzz::Mutator mutate(1, ":{}[]&*!|>-#'\"\n ,.~?%@`\\\t0e");
  int accepted = 0;
  for (int i = 0; i < 4000; ++i) {
    const std::string input = mutate(valid);
    try {
      Config c(schema());
      c.apply_yaml_text(input, "fuzz");
      c.to_yaml();
      ++accepted;
    } catch (const Error&) {
    } catch (const std::exception& e) {
      FAIL() << "not an erlvlm::Error: " << e.what() << " for:\n" << input;
    }
  }
  EXPECT_GT(accepted, 0);  // the mutations are not all fatal: the check reaches the walk
}

}  // namespace
}  // namespace erlvlm

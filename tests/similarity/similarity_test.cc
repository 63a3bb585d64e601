// The similarity-score models: model.yaml's checks, CLIP's preprocessing (by hand and against
// PIL), the scores against torch and numpy (tiny TorchScript models that write_models.py makes
// with Debian's python3-torch), and bad folders refused in one line.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "erlvlm/similarity/preprocess.h"
#include "erlvlm/similarity/similarity_model.h"
#include "models_fixture.h"

namespace erlvlm::similarity {
namespace {
namespace fs = std::filesystem;
using testing::models_dir;
using testing::pixel_frames;

fs::path scratch(const std::string& name) {
  fs::path p = fs::path(ERLVLM_BINARY_DIR) / "test_similarity_scratch" / name;
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

void write_text(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

// The message of the erlvlm::Error f throws (fails the test when it throws none).
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no erlvlm::Error";
  return "";
}

void expect_one_line(const std::string& message, const std::vector<std::string>& parts) {
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  for (const auto& p : parts) EXPECT_NE(message.find(p), std::string::npos) << "'" << p << "' not in: " << message;
}

const std::string kGoodYaml = "name: tiny\ninput_size: 16\nmean: [0.5, 0.5, 0.5]\nstd: [0.25, 0.25, 0.25]\nembed_dim: 8\n";

TEST(ModelInfo, ReadsEveryKeyAndTheOptionalText) {
  const fs::path dir = scratch("info");
  write_text(dir / "model.yaml", kGoodYaml + "text: \"The drawer is opened.\"\n");
  const ModelInfo info = read_model_info(dir.string(), ModelKind::Image);
  EXPECT_EQ(info.name, "tiny");
  EXPECT_EQ(info.input_size, 16);
  EXPECT_FLOAT_EQ(info.mean[2], 0.5f);
  EXPECT_FLOAT_EQ(info.std[0], 0.25f);
  EXPECT_EQ(info.embed_dim, 8);
  EXPECT_EQ(info.clip_frames, 0);
  EXPECT_EQ(info.text, "The drawer is opened.");
  write_text(dir / "model.yaml", kGoodYaml + "clip_frames: 32\n");
  EXPECT_EQ(read_model_info(dir.string(), ModelKind::Video).clip_frames, 32);
}

TEST(ModelInfo, EachBadKeyIsOneLineNamingTheFileAndTheKey) {
  const fs::path dir = scratch("bad_info");
  const std::string file = (dir / "model.yaml").string();
  expect_one_line(error_of([&] { read_model_info((dir / "absent").string(), ModelKind::Image); }),
                  {"absent", "no such folder", "export_clip.py"});
  expect_one_line(error_of([&] { read_model_info(dir.string(), ModelKind::Video); }),
                  {file, "no such file", "export_roboclip.py"});
  struct Case {
    std::string yaml, key;
    ModelKind kind = ModelKind::Image;
  };
  const std::vector<Case> cases = {
      {"name: [tiny\n", "model.yaml"},  // malformed YAML
      {"- 1\n- 2\n", "not a map"},
      {"input_size: 16\nmean: [0, 0, 0]\nstd: [1, 1, 1]\nembed_dim: 8\n", "name: missing"},
      {"name: t\ninput_size: 0\nmean: [0, 0, 0]\nstd: [1, 1, 1]\nembed_dim: 8\n", "input_size: must be a positive integer"},
      {"name: t\ninput_size: big\nmean: [0, 0, 0]\nstd: [1, 1, 1]\nembed_dim: 8\n", "input_size: must be a positive integer"},
      {"name: t\ninput_size: 16\nmean: [0, 0]\nstd: [1, 1, 1]\nembed_dim: 8\n", "mean: must be a list of 3"},
      {"name: t\ninput_size: 16\nmean: [0, 0, 0]\nstd: [1, 0, 1]\nembed_dim: 8\n", "std: must be a list of 3 positive"},
      {"name: t\ninput_size: 16\nmean: [0, 0, 0]\nstd: [1, 1, 1]\n", "embed_dim: missing"},
      {"name: t\ninput_size: 16\nmean: [0, 0, 0]\nstd: [1, 1, 1]\nembed_dim: 8.5\n", "embed_dim: must be a positive integer"},
      {kGoodYaml, "clip_frames: missing", ModelKind::Video},
      {kGoodYaml + "clip_frames: 0\n", "clip_frames: must be a positive integer", ModelKind::Video},
      {kGoodYaml + "clip_frames: 32\n", "clip_frames: this is a video model's folder"},
  };
  for (const auto& c : cases) {
    write_text(file, c.yaml);
    SCOPED_TRACE(c.yaml);
    expect_one_line(error_of([&] { read_model_info(dir.string(), c.kind); }), {file, c.key});
  }
}

TEST(ExportScripts, HelpWorksWithoutPyTorchOrTheModelCode) {
  for (const char* script : {"export_clip.py", "export_roboclip.py"}) {
    // torch, clip, open_clip and s3dg made unimportable: --help must not need them.
    const std::string command = "/usr/bin/python3 -c \"import runpy, sys; sys.modules.update(dict.fromkeys("
                                "['torch', 'clip', 'open_clip', 's3dg'])); sys.argv = ['x', '--help']; "
                                "runpy.run_path('" + std::string(ERLVLM_SOURCE_DIR) + "/scripts/" + script +
                                "', run_name='__main__')\" > /dev/null";
    EXPECT_EQ(std::system(command.c_str()), 0) << command;
  }
}

// ---- CLIP's preprocessing -------------------------------------------------------------------

TEST(Preprocess, CentreCropAndNormalisationByHand) {
  // A 2 x 4 frame, S = 2: the shorter side is already 2 (no resize), the crop takes columns 1
  // and 2 (left = round((4 - 2) / 2) = 1); then (v / 255 - mean) / std.
  ModelInfo info;
  info.input_size = 2;
  info.mean = {0.5f, 0.0f, 0.25f};
  info.std = {0.5f, 1.0f, 0.25f};
  std::vector<uint8_t> chw(3 * 2 * 4);
  for (size_t i = 0; i < chw.size(); ++i) chw[i] = static_cast<uint8_t>(i * 10);  // R: 0..70, G: 80..150, B: 160..230
  std::vector<float> out(3 * 2 * 2);
  preprocess_frames(chw.data(), 1, 2, 4, info, out.data());
  const std::vector<float> expected = {
      (10 / 255.f - 0.5f) / 0.5f,   (20 / 255.f - 0.5f) / 0.5f,   (50 / 255.f - 0.5f) / 0.5f,   (60 / 255.f - 0.5f) / 0.5f,
      90 / 255.f,                   100 / 255.f,                  130 / 255.f,                  140 / 255.f,
      (170 / 255.f - 0.25f) / 0.25f, (180 / 255.f - 0.25f) / 0.25f, (210 / 255.f - 0.25f) / 0.25f, (220 / 255.f - 0.25f) / 0.25f};
  for (size_t i = 0; i < out.size(); ++i) EXPECT_FLOAT_EQ(out[i], expected[i]) << i;
}

TEST(Preprocess, ResizedSizeAndCropFollowTorchvision) {
  EXPECT_EQ(resized_size(20, 28, 16), (std::pair<int64_t, int64_t>{16, 22}));  // int(16 * 28 / 20) = 22
  EXPECT_EQ(resized_size(28, 20, 16), (std::pair<int64_t, int64_t>{22, 16}));
  EXPECT_EQ(resized_size(48, 48, 224), (std::pair<int64_t, int64_t>{224, 224}));
  // A 2 x 3 frame at S = 2 needs no resize; its crop starts at left = round(0.5) = 0 (Python's
  // round, half to even), so the last column is the one cropped away.
  ModelInfo info;
  info.input_size = 2;
  info.mean = {0, 0, 0};
  info.std = {1, 1, 1};
  std::vector<uint8_t> chw(3 * 2 * 3, 0);
  for (int c = 0; c < 3; ++c) chw[c * 6 + 2] = chw[c * 6 + 5] = 255;  // the last column white
  std::vector<float> out(12);
  preprocess_frames(chw.data(), 1, 2, 3, info, out.data());
  for (float v : out) EXPECT_EQ(v, 0.0f);
}

TEST(Preprocess, AConstantFrameStaysConstantThroughEveryResize) {
  for (auto [h, w, s] : std::vector<std::array<int64_t, 3>>{{5, 7, 3}, {4, 4, 9}, {30, 20, 8}}) {
    std::vector<uint8_t> chw(3 * h * w, 200);
    std::vector<uint8_t> out(3 * s * s);
    resize_bicubic(chw.data(), h, w, s, s, out.data());
    for (uint8_t v : out) ASSERT_EQ(v, 200) << h << "x" << w << " -> " << s;
  }
}

TEST(Preprocess, RoboClipSubsamplesEveryKthFrame) {
  const auto idx = subsample_indices(128, 32);  // RoboCLIP's frames[::4] of a 128-step episode
  ASSERT_EQ(idx.size(), 32u);
  for (int64_t i = 0; i < 32; ++i) EXPECT_EQ(idx[i], 4 * i);
  EXPECT_EQ(subsample_indices(3, 4), (std::vector<int64_t>{0, 0, 1, 2}));  // a short episode repeats frames
  EXPECT_EQ(subsample_indices(500, 1), (std::vector<int64_t>{0}));
}

TEST(Preprocess, ResizeIsPilsBicubicBitForBit) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << testing::kSkipMessage;
  const auto expected = nlohmann::json::parse(read_file(dir + "/expected.json"));
  for (const auto& c : expected["resize"]) {
    const int64_t h = c["h"], w = c["w"], oh = c["out_h"], ow = c["out_w"];
    const auto frame = pixel_frames(1, h, w, 3);
    std::vector<uint8_t> out(3 * oh * ow);
    resize_bicubic(frame.data(), h, w, oh, ow, out.data());
    const auto want = c["pixels"].get<std::vector<int>>();
    int wrong = 0;
    for (size_t i = 0; i < out.size(); ++i) wrong += out[i] != want[i];
    EXPECT_EQ(wrong, 0) << h << "x" << w << " -> " << oh << "x" << ow;
  }
}

// ---- Scores against torch and numpy ------------------------------------------------------------

torch::Tensor frames_tensor(int64_t n, int64_t h, int64_t w, int64_t first) {
  auto v = pixel_frames(n, h, w, first);
  return torch::from_blob(v.data(), {n, 3, h, w}, torch::kUInt8).clone();
}

TEST(SimilarityModel, ClipScoresAreTwiceTheCosineMinusOneAsNumpyComputesThem) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << testing::kSkipMessage;
  const auto expected = nlohmann::json::parse(read_file(dir + "/expected.json"))["clip_scores"].get<std::vector<double>>();
  SimilarityModel model(dir + "/image", ModelKind::Image);
  EXPECT_EQ(model.info().name, "tiny-clip");
  const auto frames = frames_tensor(5, 20, 24, 0);  // resized to 16 x 19, cropped to 16 x 16
  for (int64_t batch : {1, 2, 5, 256}) {
    const auto scores = model.frame_scores(frames, batch);
    ASSERT_EQ(scores.numel(), 5);
    for (int64_t i = 0; i < 5; ++i) EXPECT_NEAR(scores[i].item<double>(), expected[i], 1e-5) << "batch " << batch;
  }
  EXPECT_EQ(model.embed_frames(frames.slice(0, 0, 0), 4).size(0), 0);
}

TEST(SimilarityModel, EpisodeScoreIsTheDotProductWithTheDescriptionOrTheDemo) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << testing::kSkipMessage;
  const auto expected = nlohmann::json::parse(read_file(dir + "/expected.json"));
  SimilarityModel model(dir + "/video", ModelKind::Video);
  EXPECT_EQ(model.info().clip_frames, 4);
  const auto episode = frames_tensor(10, 12, 12, 20);
  EXPECT_NEAR(model.episode_score(episode), expected["episode_score"].get<double>(), 1e-4);
  // Only the subsampled frames count: changing another leaves the score as it was.
  auto changed = episode.clone();
  changed[1].fill_(0);
  EXPECT_FLOAT_EQ(model.episode_score(changed), model.episode_score(episode));
  changed[2].fill_(0);  // frame 2 is one of floor(i * 10 / 4) = 0, 2, 5, 7
  EXPECT_NE(model.episode_score(changed), model.episode_score(episode));
  model.use_demo_video(dir + "/video/demo_video.pt");
  EXPECT_NEAR(model.episode_score(episode), expected["demo_score"].get<double>(), 1e-4);
}

// scripts/export_clip.py and export_roboclip.py, run by write_models.py on stand-ins of the clip
// package and of S3D with their interfaces, write folders that load and score as in Python.
TEST(SimilarityModel, TheExportScriptsWriteFoldersThatScoreAsInPython) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << testing::kSkipMessage;
  const auto expected = nlohmann::json::parse(read_file(dir + "/expected.json"))["exported"];
  SimilarityModel clip(dir + "/exported_clip", ModelKind::Image);
  EXPECT_EQ(clip.info().name, "ViT-L/14@336px");
  EXPECT_EQ(clip.info().input_size, 16);
  EXPECT_FLOAT_EQ(clip.info().mean[1], 0.2f);
  EXPECT_FLOAT_EQ(clip.info().std[2], 0.7f);
  EXPECT_EQ(clip.info().text, "The drawer is opened.");
  const auto scores = clip.frame_scores(frames_tensor(3, 20, 20, 0), 2);
  const auto want = expected["clip_scores"].get<std::vector<double>>();
  for (int64_t i = 0; i < 3; ++i) EXPECT_NEAR(scores[i].item<double>(), want[i], 1e-5);
  SimilarityModel roboclip(dir + "/exported_roboclip", ModelKind::Video);
  EXPECT_EQ(roboclip.info().clip_frames, 4);
  EXPECT_FLOAT_EQ(roboclip.info().std[0], 1.0f / 255);  // RoboCLIP's raw 0-255 values
  EXPECT_NEAR(roboclip.episode_score(frames_tensor(8, 12, 12, 20)), expected["episode_score"].get<double>(), 1e-4);
}

TEST(SimilarityModel, BadFoldersAreRefusedInOneLineNamingTheFile) {
  const std::string dir = models_dir();
  if (dir.empty()) GTEST_SKIP() << testing::kSkipMessage;
  struct Case {
    std::string folder;
    std::vector<std::string> parts;
    ModelKind kind = ModelKind::Image;
  };
  const std::vector<Case> cases = {
      {"bad_input_size", {"bad_input_size/image_encoder.pt", "does not take a 1x3x12x12 batch", "input_size 12",
                          "RuntimeError: mat1 and mat2 shapes cannot be multiplied (1x432 and 768x32)"}},
      {"bad_embed_dim", {"bad_embed_dim/text_embedding.pt", "7 values", "embed_dim is 8"}},
      {"bad_encoder_output", {"bad_encoder_output/image_encoder.pt", "returns 1x6", "embed_dim is 8"}},
      {"bad_no_mean", {"bad_no_mean/model.yaml", "mean: missing"}},
      {"bad_video_as_image", {"bad_video_as_image/model.yaml", "clip_frames", "video model's folder"}},
      {"bad_missing_encoder", {"bad_missing_encoder/image_encoder.pt", "no such file"}},
      {"bad_garbage_encoder", {"bad_garbage_encoder/image_encoder.pt", "not a TorchScript file"}},
      {"bad_yaml", {"bad_yaml/model.yaml"}},
      {"bad_text_not_tensor", {"bad_text_not_tensor/text_embedding.pt", "not a tensor"}},
      {"image", {"image/model.yaml", "clip_frames: missing"}, ModelKind::Video},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.folder);
    expect_one_line(error_of([&] { SimilarityModel(dir + "/" + c.folder, c.kind); }), c.parts);
  }
  SimilarityModel video(dir + "/video", ModelKind::Video);
  expect_one_line(error_of([&] { video.use_demo_video(dir + "/image/text_embedding.pt"); }),
                  {"image/text_embedding.pt", "uint8 T x H x W x 3"});
}

}  // namespace
}  // namespace erlvlm::similarity

// Rendering: non-blank frames that follow the object, configurable size, orientation, and
// set_state + render reproducing a frame.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>
#include <thread>

#include "env_test_util.h"
#include "erlvlm/core/error.h"
#include "metaworld/sawyer_env.h"
#include "metaworld/sawyer_task.h"
#include "render/renderer.h"

namespace erlvlm::env::testing {
namespace {

#define ERLVLM_SKIP_WITHOUT_RENDERING()                                   \
  do {                                                                    \
    std::string why;                                                      \
    if (!rendering_available(&why)) GTEST_SKIP() << "no EGL: " << why;    \
  } while (0)

double pixel_stddev(const Image& image) {
  double sum = 0, sum_sq = 0;
  for (uint8_t v : image.pixels) sum += v, sum_sq += double(v) * v;
  const double n = image.pixels.size();
  return std::sqrt(std::max(0.0, sum_sq / n - (sum / n) * (sum / n)));
}

int changed_pixels(const Image& a, const Image& b) {
  int changed = 0;
  for (size_t i = 0; i < a.pixels.size(); i += 3)
    changed += std::abs(a.pixels[i] - b.pixels[i]) + std::abs(a.pixels[i + 1] - b.pixels[i + 1]) +
                   std::abs(a.pixels[i + 2] - b.pixels[i + 2]) > 30;
  return changed;
}

class RenderTest : public ::testing::TestWithParam<EnvCase> {};

TEST_P(RenderTest, FramesAreNonBlankAndFollowTheObject) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto env = make_test_env(GetParam());
  std::vector<double> obs = env->reset(0);
  const Image start = env->render();
  ASSERT_EQ(start.width, 224);
  ASSERT_EQ(start.height, 224);
  EXPECT_GT(pixel_stddev(start), 10.0) << "a blank or flat image";
  for (int i = 0; i < 120; ++i) obs = env->step(env->expert_action(obs)).observation;
  const Image later = env->render();
  EXPECT_GT(changed_pixels(start, later), 100) << "moving the object should change the frame";
  EXPECT_EQ(changed_pixels(later, env->render()), 0) << "rendering twice gives the same frame";
}

TEST_P(RenderTest, SetStateReproducesTheFrame) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto env = make_test_env(GetParam(), {"image_size=96", "init=random"});
  std::vector<double> obs = env->reset(3);
  for (int i = 0; i < 30; ++i) obs = env->step(env->expert_action(obs)).observation;
  const std::vector<double> state = env->state();
  const Image frame = env->render();
  for (int i = 0; i < 30; ++i) obs = env->step(env->expert_action(obs)).observation;
  env->set_state(state);
  const Image again = env->render();
  EXPECT_EQ(again.width, 96);
  EXPECT_EQ(frame.pixels, again.pixels);

  // As the trainer does it: another env of the same config re-renders a stored state, whose
  // drawer or goal position (random starts move them) differs from its own episode's.
  auto other = make_test_env(GetParam(), {"image_size=96", "init=random"});
  other->reset(8);
  other->set_state(state);
  EXPECT_EQ(frame.pixels, other->render().pixels);
}

TEST_P(RenderTest, RenderingDoesNotChangeTheTrajectory) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto rendered = make_test_env(GetParam(), {"image_size=32"});
  auto plain = make_test_env(GetParam());
  std::vector<double> a = rendered->reset(0), b = plain->reset(0);
  for (int i = 0; i < 40; ++i) {
    rendered->render();
    a = rendered->step(rendered->expert_action(a)).observation;
    b = plain->step(plain->expert_action(b)).observation;
    ASSERT_EQ(a, b) << "step " << i;
  }
}

// Fast mode leaves reflections out because no reflecting plane is in view of the tasks' own
// cameras: along an expert and a random-action episode, at the full 224 px, every frame is
// the same bytes as with reflections drawn (which cost ~40% of a fast frame with llvmpipe).
TEST_P(RenderTest, FastDropsOnlyInvisibleReflections) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto fast = make_test_env(GetParam(), {"init=random"});
  const std::map<std::string, std::unique_ptr<metaworld::SawyerTask> (*)()> tasks = {
      {"sweep-into", metaworld::make_sweep_into_task},
      {"drawer-open", metaworld::make_drawer_open_task},
      {"soccer", metaworld::make_soccer_task}};
  metaworld::SawyerOptions options;
  options.start = metaworld::StartMode::Random;
  options.assets = GetParam().assets == "builtin" ? "builtin" : "metaworld:" + metaworld_assets_dir();
  options.render_quality.reflections = true;
  metaworld::SawyerEnv reflecting(tasks.at(GetParam().task)(), options);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> uniform(-1, 1);
  for (int episode = 0; episode < 2; ++episode) {
    std::vector<double> a = fast->reset(episode), b = reflecting.reset(episode);
    for (int i = 0; i < 150; ++i) {
      std::vector<double> action = fast->expert_action(a);
      if (episode == 1)
        for (double& v : action) v = uniform(rng);
      a = fast->step(action).observation;
      b = reflecting.step(action).observation;
      if (i % 30 == 0) ASSERT_EQ(fast->render().pixels, reflecting.render().pixels) << "episode " << episode << " step " << i;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Tasks, RenderTest, ::testing::ValuesIn(all_cases()), case_name);

// ERL-VLM's drawer-open view is upright: the drawer (green) in the middle, the table top
// (brown) around and below it. Upside down, the table would fill the top of the image.
TEST(RenderOrientation, DrawerOpenIsUpright) {
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto env = make_test_env({"drawer-open", "builtin"});
  env->reset(0);
  const Image image = env->render();
  auto mean_row = [&image](auto is_colour) {
    double sum = 0;
    int count = 0;
    for (int y = 0; y < image.height; ++y)
      for (int x = 0; x < image.width; ++x)
        if (is_colour(image.at(x, y))) sum += y, ++count;
    return count > 50 ? sum / count : -1.0;
  };
  const double green = mean_row([](const uint8_t* p) { return p[1] > p[0] + 40 && p[1] > p[2] + 40; });
  const double brown = mean_row([](const uint8_t* p) { return p[0] > p[1] + 20 && p[1] > p[2] + 10; });
  ASSERT_GT(green, 0) << "no drawer in view";
  ASSERT_GT(brown, 0) << "no table in view";
  EXPECT_GT(brown, green);
}

TEST(RenderCamera, AnotherCameraAndSizeCanBeChosen) {
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto task_camera = make_test_env({"sweep-into", "builtin"}, {"image_size=64"});
  auto top = make_test_env({"sweep-into", "builtin"}, {"image_size=64", "camera=topview"});
  task_camera->reset(0);
  top->reset(0);
  const Image a = task_camera->render(), b = top->render();
  EXPECT_EQ(b.width, 64);
  EXPECT_GT(changed_pixels(a, b), 100);
}

// Any thread may render after another (a Python thread, a vector env's workers): the frame is
// the one the main thread renders of the same state.
TEST(RenderThreads, AnotherThreadRendersAfterThisOne) {
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto env = make_test_env({"drawer-open", "builtin"}, {"image_size=64"});
  env->reset(0);
  const Image here = env->render();
  for (int round = 0; round < 2; ++round) {
    Image there;
    std::string error;
    std::thread worker([&] {
      try {
        there = env->render();
      } catch (const std::exception& e) {
        error = e.what();
      }
    });
    worker.join();
    EXPECT_EQ(error, "");
    EXPECT_EQ(there.pixels, here.pixels);
    EXPECT_EQ(env->render().pixels, here.pixels);  // and this thread again
  }
}

TEST(RenderQuality, FullQualityDiffersFromFast) {
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto fast = make_test_env({"soccer", "builtin"});
  auto full = make_test_env({"soccer", "builtin"}, {"render_quality=full"});
  fast->reset(0);
  full->reset(0);
  EXPECT_GT(changed_pixels(fast->render(), full->render()), 0) << "shadows should show";
}

// RL-VLM-F's frames: a larger render, a square cut out of it, resized to image_size.
TEST(RenderCrop, AFrameIsTheCropOfTheLargerRenderResized) {
  ERLVLM_SKIP_WITHOUT_RENDERING();
  auto whole = make_test_env({"sweep-into", "builtin"}, {"image_size=96"});
  auto cropped = make_test_env({"sweep-into", "builtin"}, {"image_size=24", "render_size=96", "render_crop=[20, 30, 48]"});
  whole->reset(0);
  cropped->reset(0);
  const Image got = cropped->render();
  EXPECT_EQ(got.width, 24);
  EXPECT_EQ(got.pixels, resize_image(crop_square(whole->render(), 20, 30, 48), 24, 24).pixels);
  for (const char* bad : {"render_crop=[60, 0, 48]", "render_crop=[1, 2]", "render_crop=[1.5, 2, 3]"}) {
    try {
      make_test_env({"sweep-into", "builtin"}, {"image_size=24", "render_size=96", bad});
      ADD_FAILURE() << bad << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("render_crop"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace erlvlm::env::testing

#include "erlvlm/train/frame_store.h"

#include <gtest/gtest.h>

#include <random>
#include <thread>

#include "erlvlm/core/error.h"
#include "erlvlm/env/env.h"

namespace erlvlm::train {
namespace {

// A frame like a rendered one: flat regions and edges, plus some noise.
std::vector<uint8_t> scene(int64_t size, int seed) {
  std::mt19937 rng(seed);
  std::vector<uint8_t> f(3 * size * size);
  for (int64_t c = 0; c < 3; ++c)
    for (int64_t y = 0; y < size; ++y)
      for (int64_t x = 0; x < size; ++x)
        f[(c * size + y) * size + x] = static_cast<uint8_t>((x / 16 + y / 16 + c + seed) % 4 * 60 + rng() % 3);
  return f;
}

TEST(CompressedFrames, RoundTripIsExactAndSmaller) {
  const int64_t size = 64, bytes = 3 * size * size;
  CompressedFrames store(4, bytes);
  auto a = scene(size, 1), b = scene(size, 2);
  store.put(0, a.data());
  store.put(3, b.data());
  EXPECT_TRUE(store.has(0));
  EXPECT_FALSE(store.has(1));
  std::vector<uint8_t> out(bytes);
  store.get(0, out.data());
  EXPECT_EQ(out, a);
  store.get(3, out.data());
  EXPECT_EQ(out, b);
  EXPECT_LT(store.compressed_bytes(), bytes);  // two frames in less than one raw frame
  // Overwriting a slot (the ring buffer wrapping) replaces the frame and its byte count.
  const int64_t before = store.compressed_bytes();
  store.put(0, b.data());
  store.get(0, out.data());
  EXPECT_EQ(out, b);
  EXPECT_NEAR(static_cast<double>(store.compressed_bytes()), static_cast<double>(before), before * 0.5);
}

TEST(CompressedFrames, ReadsFromSeveralThreadsAgree) {
  const int64_t size = 48, bytes = 3 * size * size;
  CompressedFrames store(8, bytes);
  for (int i = 0; i < 8; ++i) store.put(i, scene(size, i).data());
  std::vector<int> wrong(2, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t)
    threads.emplace_back([&, t] {
      std::vector<uint8_t> out(bytes);
      for (int rep = 0; rep < 50; ++rep)
        for (int i = 0; i < 8; ++i) {
          store.get(i, out.data());
          wrong[t] += out != scene(size, i);
        }
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(wrong[0] + wrong[1], 0);
}

// The memory figure the paper preset relies on: rendered 224 px frames (planar, as stored) along
// expert episodes compress at least 5x (measured 6.4-7.4x: 20-23 KB; the README's figure).
TEST(CompressedFrames, RenderedTaskFramesCompressFiveTimes) {
  const int64_t size = 224, plane = size * size, bytes = 3 * plane;
  for (const char* task : {"sweep-into", "drawer-open", "soccer"}) {
    auto env = env::make_env(Config::resolve(env::env_config_schema(), {}, {std::string("task=") + task}));
    auto obs = env->reset(7);
    CompressedFrames store(10, bytes);
    std::vector<uint8_t> chw(bytes);
    for (int frame = 0; frame < 10; ++frame) {
      for (int k = 0; k < 15; ++k) obs = env->step(env->expert_action(obs)).observation;
      Image img = env->render();
      for (int64_t p = 0; p < plane; ++p)
        for (int c = 0; c < 3; ++c) chw[c * plane + p] = img.pixels[p * 3 + c];
      store.put(frame, chw.data());
    }
    const double mean = store.compressed_bytes() / 10.0;
    std::printf("%s: %.1f KB a compressed 224 px frame (raw %lld KB)\n", task, mean / 1024,
                static_cast<long long>(bytes / 1024));
    EXPECT_LT(mean, bytes / 5.0) << task;
  }
}

TEST(CompressedFrames, EmptyOrOutOfRangeSlotsAreErrors) {
  CompressedFrames store(2, 12);
  std::vector<uint8_t> out(12);
  try {
    store.get(1, out.data());
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("slot 1 holds no frame"), std::string::npos) << e.what();
  }
  try {
    store.put(2, out.data());
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("slot 2 outside 0..1"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace erlvlm::train

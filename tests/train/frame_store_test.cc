#include "erlvlm/train/frame_store.h"

#include <gtest/gtest.h>

#include <fstream>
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
}

TEST(CompressedFrames, OverwritingASlotReplacesItsFrameAndByteCount) {
  const int64_t size = 64, bytes = 3 * size * size;
  CompressedFrames store(4, bytes);
  auto a = scene(size, 1), b = scene(size, 2);
  store.put(0, a.data());
  const int64_t a_bytes = store.compressed_bytes();
  store.put(3, b.data());
  const int64_t b_bytes = store.compressed_bytes() - a_bytes;
  EXPECT_LT(a_bytes, b_bytes);  // the first frame is the reference: it codes to almost nothing
  // The ring buffer wrapping: slot 0 now holds b; the reference stays a, which slot 3 needs.
  store.put(0, b.data());
  EXPECT_EQ(store.compressed_bytes(), 2 * b_bytes);
  std::vector<uint8_t> out(bytes);
  store.get(0, out.data());
  EXPECT_EQ(out, b);
  store.get(3, out.data());
  EXPECT_EQ(out, b);
}

// What makes the paper preset's buffer small: a frame is coded against the store's first
// frame, so a frame that differs from it in one patch costs far less than the same frame
// in a store that began with another scene.
TEST(CompressedFrames, FramesAreCodedAgainstTheFirstFrame) {
  const int64_t size = 64, bytes = 3 * size * size;
  auto first = scene(size, 1), other = scene(size, 5);
  auto patched = first;
  for (int64_t c = 0; c < 3; ++c)
    for (int64_t y = 20; y < 28; ++y)
      for (int64_t x = 30; x < 38; ++x) patched[(c * size + y) * size + x] = static_cast<uint8_t>(x * y + c);
  auto cost_after = [&](const std::vector<uint8_t>& opening) {
    CompressedFrames store(2, bytes);
    store.put(0, opening.data());
    const int64_t before = store.compressed_bytes();
    store.put(1, patched.data());
    std::vector<uint8_t> out(bytes);
    store.get(1, out.data());
    EXPECT_EQ(out, patched);
    return store.compressed_bytes() - before;
  };
  const int64_t against_first = cost_after(first), against_other = cost_after(other);
  EXPECT_LT(against_first * 4, against_other) << against_first << " against " << against_other << " bytes";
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
// expert episodes compress at least 10x against the first (measured 0.9-7.5 KB: 20-160x; the
// README's figure; 20-23 KB each on its own).
TEST(CompressedFrames, RenderedTaskFramesCompressTenTimes) {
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
    EXPECT_LT(mean, bytes / 10.0) << task;
  }
}

int64_t resident_bytes() {
  std::ifstream statm("/proc/self/statm");
  int64_t size = 0, resident = 0;
  statm >> size >> resident;
  return resident * 4096;
}

// The store's memory is its compressed bytes: a slot must not keep the capacity (about a raw
// frame) that zstd's output bound needs (it did once: 134 KB a 224 px frame, not 23).
TEST(CompressedFrames, HoldsAboutItsCompressedBytesInMemory) {
  const int64_t size = 224, bytes = 3 * size * size, count = 1000;
  std::vector<std::vector<uint8_t>> frames;
  for (int seed = 0; seed < 4; ++seed) frames.push_back(scene(size, seed));
  const int64_t before = resident_bytes();
  CompressedFrames store(count, bytes);
  for (int pass = 0; pass < 2; ++pass)  // the second pass overwrites, as the ring buffer does
    for (int64_t slot = 0; slot < count; ++slot) store.put(slot, frames[(slot + pass) % 4].data());
  const int64_t held = resident_bytes() - before;
  EXPECT_LT(held, 2 * store.compressed_bytes() + (4 << 20))
      << held / count << " bytes resident a frame, " << store.compressed_bytes() / count << " compressed";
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

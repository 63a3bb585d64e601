#include "conv_infer_kernel.h"
#include "kernel_level.h"

#include <gtest/gtest.h>
#include <random>
#include <thread>
#include <sys/mman.h>
#include <unistd.h>
#include <torch/torch.h>

#include "erlvlm/core/system.h"

namespace erlvlm::reward::kernels {
namespace {

struct Shape {
  int64_t channels, kernel, stride, height, width, banks, filters = 16;
};

// Input memory that ends where an unreadable page begins: a read past the images faults.
template <typename T>
class GuardedImages {
 public:
  explicit GuardedImages(int64_t elements) {
    const size_t page = static_cast<size_t>(sysconf(_SC_PAGESIZE));
    const size_t bytes = static_cast<size_t>(elements) * sizeof(T);
    size_ = (bytes + page - 1) / page * page + page;
    base_ = static_cast<char*>(mmap(nullptr, size_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0));
    EXPECT_NE(base_, MAP_FAILED);
    EXPECT_EQ(mprotect(base_ + size_ - page, page, PROT_NONE), 0);
    data_ = reinterpret_cast<T*>(base_ + size_ - page - bytes);
  }
  ~GuardedImages() { munmap(base_, size_); }
  T* data() { return data_; }

 private:
  char* base_ = nullptr;
  size_t size_ = 0;
  T* data_ = nullptr;
};

// The kernel's output against torch's float convolution + ReLU of the same values (in bf16:
// rounded to bf16).
template <typename T>
void expect_matches_torch(const Shape& s, int64_t images) {
  constexpr bool bf16 = ConvRelu<T>::kBf16;
  const auto dtype = bf16 ? torch::kBFloat16 : torch::kFloat32;
  SCOPED_TRACE("channels " + std::to_string(s.channels) + " kernel " + std::to_string(s.kernel) + " stride " +
               std::to_string(s.stride) + " " + std::to_string(s.height) + "x" + std::to_string(s.width) +
               " banks " + std::to_string(s.banks) + " filters " + std::to_string(s.filters));
  torch::manual_seed(s.channels * 100 + s.kernel * 10 + s.banks + s.filters);
  auto x = torch::rand({images, s.channels, s.height, s.width}).to(dtype);
  std::vector<torch::Tensor> weights, biases;
  std::vector<const float*> weight_ptrs, bias_ptrs;
  // Weights scaled by the fan-in so that every layer's outputs stay near 1.
  const double scale = 0.3 * std::sqrt(15.0 / static_cast<double>(s.channels * s.kernel * s.kernel));
  for (int64_t m = 0; m < s.banks; ++m) {
    weights.push_back(torch::randn({s.filters, s.channels, s.kernel, s.kernel}) * scale);
    biases.push_back(torch::randn({s.filters}) * 0.1);
    weight_ptrs.push_back(weights.back().data_ptr<float>());
    bias_ptrs.push_back(biases.back().data_ptr<float>());
  }
  ConvRelu<T> conv;
  conv.pack(weight_ptrs, bias_ptrs, s.filters, s.channels, s.kernel, s.stride);
  ASSERT_EQ(conv.banks(), s.banks);
  const int64_t oh = conv.output_size(s.height), ow = conv.output_size(s.width);
  ASSERT_EQ(oh, (s.height - s.kernel) / s.stride + 1);

  auto nhwc = x.permute({0, 2, 3, 1}).contiguous();
  GuardedImages<T> input(nhwc.numel());
  std::memcpy(input.data(), nhwc.data_ptr(), nhwc.numel() * sizeof(T));
  std::vector<torch::Tensor> outs;
  std::vector<T*> out_ptrs;
  for (int64_t m = 0; m < s.banks; ++m) {
    outs.push_back(torch::full({images, oh, ow, s.filters}, 7.0, dtype));  // all overwritten
    out_ptrs.push_back(static_cast<T*>(outs.back().data_ptr()));
  }
  conv.run(input.data(), images, s.height, s.width, out_ptrs.data());

  for (int64_t m = 0; m < s.banks; ++m) {
    auto w = weights[m].to(dtype).to(torch::kFloat32);
    auto b = biases[m].to(dtype).to(torch::kFloat32);
    auto expected = torch::conv2d(x.to(torch::kFloat32), w, b, s.stride).relu().permute({0, 2, 3, 1});
    auto got = outs[m].to(torch::kFloat32);
    // bf16: the float sum rounded once to bf16, within half a bf16 step (2^-9 relative); both:
    // plus float accumulation noise (the sums in another order).
    auto excess = (got - expected).abs() - (expected.abs() * (bf16 ? std::ldexp(1.0, -8) : 1e-5) + 1e-5);
    EXPECT_LE(excess.max().item<double>(), 0.0) << "bank " << m;
    EXPECT_GT((expected > 0).to(torch::kFloat32).mean().item<double>(), 0.2);  // ReLU not all zero
    EXPECT_EQ((got < 0).sum().item<int64_t>(), 0);
  }
}

// The reward CNN's conv1 (3 channels, 5x5, stride 3; rows of 15 inputs: a half pair in bf16)
// for three members at once, then conv2-conv4 as the 224 px net has them (16/32/64 channels into
// 32/64/128 filters; rows of 36, 17 and 8 outputs: full passes and tails). Then even and odd
// row lengths, widths that leave every tail length after the passes, non-square images, bank
// counts around the kernel's group of 4 blocks, and banks of several blocks.
template <typename T>
void expect_every_shape_matches_torch() {
  expect_matches_torch<T>({3, 5, 3, 56, 56, 3}, 3);
  expect_matches_torch<T>({16, 3, 2, 74, 74, 1, 32}, 2);
  expect_matches_torch<T>({32, 3, 2, 36, 36, 1, 64}, 2);
  expect_matches_torch<T>({64, 3, 2, 17, 17, 1, 128}, 2);
  expect_matches_torch<T>({1, 3, 1, 13, 29, 1}, 2);
  expect_matches_torch<T>({2, 3, 2, 20, 35, 2}, 2);
  expect_matches_torch<T>({4, 2, 1, 9, 17, 4}, 2);
  expect_matches_torch<T>({3, 5, 3, 26, 41, 5}, 1);
  expect_matches_torch<T>({5, 3, 1, 7, 30, 2, 48}, 2);  // 6 blocks: a pass of 4 and one of 2
  expect_matches_torch<T>({6, 2, 1, 5, 16, 1, 80}, 1);  // 5 blocks: 4 and 1
  // The nets' own layers run AVX-512 loops with their pixel step fixed at compile time (a fit's
  // conv1 of one member, the inference's of three, conv2-conv4), in passes of 16, 8, 12, 6 and
  // 8 pixels: rows of every length up to two passes, so that each of those loops runs every
  // tail. One output row and two: the AVX2 loops' passes of 6 run across rows, and these
  // images' pixel counts end in every remainder of 6.
  struct Layer { int64_t channels, kernel, stride, banks, filters, pass; };
  for (const Layer l : {Layer{3, 5, 3, 1, 16, 16}, Layer{3, 5, 3, 3, 16, 8}, Layer{16, 3, 2, 1, 32, 12},
                        Layer{32, 3, 2, 1, 64, 6}, Layer{64, 3, 2, 1, 128, 8}})
    for (int64_t height : {l.kernel, l.kernel + l.stride})
      for (int64_t ow = 1; ow <= 2 * l.pass; ++ow) {
        const int64_t width = (ow - 1) * l.stride + l.kernel;
        expect_matches_torch<T>({l.channels, l.kernel, l.stride, height, width, l.banks, l.filters}, 1);
      }
}

TEST(ConvBf16, MatchesTorchOnTheNetsShapesAndOthers) {
  if (level() < level_for(true)) GTEST_SKIP() << "no AVX512-BF16 at this CPU level";
  expect_every_shape_matches_torch<uint16_t>();
}

TEST(ConvF32, MatchesTorchOnTheNetsShapesAndOthers) {
  if (level() < level_for(false)) GTEST_SKIP() << "neither AVX-512 nor AVX2 at this CPU level";
  expect_every_shape_matches_torch<float>();
}

// The AVX2 loops (CPUs without AVX-512) on every CPU that has AVX2: passes of 6 pixels that run
// on across rows, one block of 16 filters at a time, the images above ending in every tail.
TEST(ConvF32, Avx2LoopsMatchTorchOnTheNetsShapesAndOthers) {
  if (level() < level_for(false)) GTEST_SKIP() << "no AVX2 at this CPU level";
  LevelCap avx2(CpuLevel::Avx2);
  expect_every_shape_matches_torch<float>();
}

// run_box against run: the box's outputs bit for bit, every other output untouched. Boxes of
// one pixel at either corner, whole rows, part rows, a column, the whole output; on the nets'
// layers (conv1 of three members, conv2-conv4 at their 224 px sizes).
template <typename T>
void expect_boxes_are_runs_outputs() {
  struct Layer { int64_t channels, kernel, stride, side, banks, filters; };
  for (const Layer l : {Layer{3, 5, 3, 56, 3, 16}, Layer{16, 3, 2, 74, 1, 32}, Layer{32, 3, 2, 36, 1, 64},
                        Layer{64, 3, 2, 17, 1, 128}}) {
    torch::manual_seed(l.channels);
    std::vector<torch::Tensor> weights, biases;
    std::vector<const float*> weight_ptrs, bias_ptrs;
    for (int64_t m = 0; m < l.banks; ++m) {
      weights.push_back(torch::randn({l.filters, l.channels, l.kernel, l.kernel}) * 0.3);
      biases.push_back(torch::randn({l.filters}) * 0.1);
      weight_ptrs.push_back(weights.back().data_ptr<float>());
      bias_ptrs.push_back(biases.back().data_ptr<float>());
    }
    ConvRelu<T> conv;
    conv.pack(weight_ptrs, bias_ptrs, l.filters, l.channels, l.kernel, l.stride);
    const int64_t o = conv.output_size(l.side), bank_size = o * o * l.filters;
    auto x = torch::rand({l.side, l.side, l.channels}).to(ConvRelu<T>::kBf16 ? torch::kBFloat16 : torch::kFloat32);
    GuardedImages<T> input(x.numel());
    std::memcpy(input.data(), x.data_ptr(), x.numel() * sizeof(T));
    std::vector<T> whole(l.banks * bank_size);
    std::vector<T*> whole_out;
    for (int64_t b = 0; b < l.banks; ++b) whole_out.push_back(whole.data() + b * bank_size);
    conv.run(input.data(), 1, l.side, l.side, whole_out.data());
    using Box = typename ConvRelu<T>::Box;
    for (const Box box : {Box{0, 1, 0, 1}, Box{o - 1, o, o - 1, o}, Box{2, 5, 0, o}, Box{1, o - 1, 3, o - 2},
                          Box{0, o, 4, 5}, Box{0, o, 0, o}}) {
      SCOPED_TRACE("layer of " + std::to_string(l.channels) + " channels, box rows " + std::to_string(box.y0) + ".." +
                   std::to_string(box.y1) + " columns " + std::to_string(box.x0) + ".." + std::to_string(box.x1));
      const T unset = whole[0] == T{} ? T{1} : T{};  // a value the first output is not
      std::vector<T> part(whole.size(), unset);
      std::vector<T*> part_out;
      for (int64_t b = 0; b < l.banks; ++b) part_out.push_back(part.data() + b * bank_size);
      conv.run_box(input.data(), l.side, l.side, part_out.data(), box);
      int64_t wrong = 0, touched = 0;
      for (int64_t b = 0; b < l.banks; ++b)
        for (int64_t y = 0; y < o; ++y)
          for (int64_t xo = 0; xo < o; ++xo)
            for (int64_t f = 0; f < l.filters; ++f) {
              const int64_t at = b * bank_size + (y * o + xo) * l.filters + f;
              const bool inside = y >= box.y0 && y < box.y1 && xo >= box.x0 && xo < box.x1;
              if (inside) wrong += std::memcmp(&part[at], &whole[at], sizeof(T)) != 0;
              else touched += std::memcmp(&part[at], &unset, sizeof(T)) != 0;
            }
      EXPECT_EQ(wrong, 0);
      EXPECT_EQ(touched, 0);
    }
    EXPECT_ANY_THROW(conv.run_box(input.data(), l.side, l.side, whole_out.data(), Box{0, o + 1, 0, 1}));
  }
}

TEST(ConvF32, BoxesAreRunsOutputsBitForBit) {
  if (level() < level_for(false)) GTEST_SKIP() << "neither AVX-512 nor AVX2 at this CPU level";
  expect_boxes_are_runs_outputs<float>();
}

TEST(ConvF32, Avx2LoopsBoxesAreRunsOutputsBitForBit) {
  if (level() < level_for(false)) GTEST_SKIP() << "no AVX2 at this CPU level";
  LevelCap avx2(CpuLevel::Avx2);
  expect_boxes_are_runs_outputs<float>();
}

TEST(ConvBf16, BoxesAreRunsOutputsBitForBit) {
  if (level() < level_for(true)) GTEST_SKIP() << "no AVX512-BF16 at this CPU level";
  expect_boxes_are_runs_outputs<uint16_t>();
}

// Random nets of the reward CNN's shapes (3 members) for `size` px images.
template <typename T>
struct RandomNets {
  std::vector<torch::Tensor> kept;
  std::vector<typename ImageNets<T>::Member> members;
  RandomNets(int64_t size, uint64_t seed) {
    torch::manual_seed(seed);
    struct Conv { int64_t channels, filters, kernel, stride; };
    int64_t side = size;
    for (int m = 0; m < 3; ++m) {
      typename ImageNets<T>::Member member;
      side = size;
      for (const Conv c : {Conv{3, 16, 5, 3}, Conv{16, 32, 3, 2}, Conv{32, 64, 3, 2}, Conv{64, 128, 3, 2}}) {
        const double scale = 1.5 / std::sqrt(static_cast<double>(c.channels * c.kernel * c.kernel));
        kept.push_back(torch::randn({c.filters, c.channels, c.kernel, c.kernel}) * scale);
        kept.push_back(torch::randn({c.filters}) * 0.1);
        member.convs.push_back({kept[kept.size() - 2].data_ptr<float>(), kept.back().data_ptr<float>(), c.filters,
                                c.channels, c.kernel, c.stride});
        side = (side - c.kernel) / c.stride + 1;
      }
      kept.push_back(torch::randn({128 * side * side}) * (0.03 / side));  // rewards well inside tanh
      member.head_weight = kept.back().data_ptr<float>();
      member.head_bias = 0.05f * static_cast<float>(m);
      members.push_back(member);
    }
  }
};

// A reference image changes no reward by a single bit: images equal to it, differing in one
// pixel at either corner, in a patch, in a band of rows, everywhere, or only in pixels no
// window of conv1 reads (96 px: conv1's windows end at row and column 94), each alone and in
// one batch (each image's changes are undone before the next), from two threads at once, and
// after the weights change.
template <typename T>
void expect_reference_changes_no_reward(int64_t size) {
  SCOPED_TRACE(std::to_string(size) + " px");
  const int64_t pixels = size * size * 3;
  std::mt19937 rng(size);
  auto value = [&](uint8_t v) {
    const float f = static_cast<float>(v) / 255.0f;
    if constexpr (ConvRelu<T>::kBf16) return bf16_bits(f);
    else return f;
  };
  std::vector<T> reference(pixels);
  for (auto& v : reference) v = value(static_cast<uint8_t>(rng()));
  auto changed = [&](int64_t y0, int64_t y1, int64_t x0, int64_t x1) {
    auto image = reference;
    for (int64_t y = y0; y < y1; ++y)
      for (int64_t x = x0; x < x1; ++x)
        for (int64_t c = 0; c < 3; ++c) image[(y * size + x) * 3 + c] = value(static_cast<uint8_t>(rng()));
    return image;
  };
  std::vector<std::vector<T>> images = {reference,
                                        changed(0, 1, 0, 1),
                                        changed(size - 1, size, size - 1, size),
                                        reference,
                                        changed(size / 3, size / 2, size / 4, size / 2 + 7),
                                        changed(size / 2, size / 2 + 9, 0, size),
                                        changed(0, size, 0, size),
                                        changed(size - 1, size, 0, size),
                                        reference};
  const int64_t n = static_cast<int64_t>(images.size());
  std::vector<T> batch;
  for (const auto& image : images) batch.insert(batch.end(), image.begin(), image.end());

  RandomNets<T> weights(size, 3);
  ImageNets<T> plain, referenced;
  plain.pack(weights.members, size);
  referenced.pack(weights.members, size);
  referenced.set_reference(reference.data());
  ASSERT_TRUE(referenced.has_reference());
  auto rewards = [&](const ImageNets<T>& nets) {
    std::vector<float> out(3 * n);
    nets.rewards(batch.data(), n, size, out.data(), n);
    return out;
  };
  auto expect_same = [&](const std::vector<float>& a, const std::vector<float>& b) {
    ASSERT_EQ(a.size(), b.size());
    for (size_t i = 0; i < a.size(); ++i)
      EXPECT_EQ(std::memcmp(&a[i], &b[i], sizeof(float)), 0) << "member " << i / n << " image " << i % n << ": "
                                                             << a[i] << " against " << b[i];
  };
  const auto expected = rewards(plain);
  expect_same(rewards(referenced), expected);
  for (int64_t i = 0; i < n; ++i) {  // one image a call
    float one[3], want[3];
    referenced.rewards(images[i].data(), 1, size, one, 1);
    plain.rewards(images[i].data(), 1, size, want, 1);
    for (int m = 0; m < 3; ++m) EXPECT_EQ(std::memcmp(&one[m], &want[m], sizeof(float)), 0) << "image " << i;
  }
  // The changed images do reach the reward, so the equalities above compare real box outputs.
  // bf16 keeps 8 bits of each activation: at 224 px one changed pixel can round away before the
  // head (seen on Zen 4), so only fp32 is held to moving the reward by a single pixel.
  if constexpr (!ConvRelu<T>::kBf16) EXPECT_NE(expected[1], expected[0]);
  EXPECT_NE(expected[4], expected[0]);  // a patch
  EXPECT_NE(expected[5], expected[0]);  // a band across every column
  EXPECT_NE(expected[6], expected[0]);  // a whole new image
  EXPECT_EQ(expected[7], expected[0]);  // the last row, which no conv1 window reads, leaves it

  std::vector<float> first_thread, second_thread;
  std::thread a([&] { first_thread = rewards(referenced); }), b([&] { second_thread = rewards(referenced); });
  a.join(), b.join();
  expect_same(first_thread, expected);
  expect_same(second_thread, expected);

  RandomNets<T> other(size, 4);  // new weights: the reference's activations are computed again
  plain.pack(other.members, size);
  referenced.pack(other.members, size);
  const auto after = rewards(plain);
  EXPECT_NE(after[4], expected[4]);
  expect_same(rewards(referenced), after);
  referenced.set_reference(nullptr);
  EXPECT_FALSE(referenced.has_reference());
  expect_same(rewards(referenced), after);
}

TEST(ImageNetsF32, AReferenceImageChangesNoRewardByABit) {
  if (level() < level_for(false)) GTEST_SKIP() << "neither AVX-512 nor AVX2 at this CPU level";
  expect_reference_changes_no_reward<float>(96);
  expect_reference_changes_no_reward<float>(224);
}

TEST(ImageNetsF32, Avx2LoopsWithAReferenceImageChangeNoRewardByABit) {
  if (level() < level_for(false)) GTEST_SKIP() << "no AVX2 at this CPU level";
  LevelCap avx2(CpuLevel::Avx2);
  expect_reference_changes_no_reward<float>(96);
  expect_reference_changes_no_reward<float>(224);
}

TEST(ImageNetsBf16, AReferenceImageChangesNoRewardByABit) {
  if (level() < level_for(true)) GTEST_SKIP() << "no AVX512-BF16 at this CPU level";
  expect_reference_changes_no_reward<uint16_t>(96);
  expect_reference_changes_no_reward<uint16_t>(224);
}

TEST(ConvBf16, RefusesToRunUnpackedOrBadShapes) {
  ConvBf16 conv;
  uint16_t pixel[3] = {0, 0, 0};
  uint16_t* out[1] = {pixel};
  EXPECT_ANY_THROW(conv.run(pixel, 1, 1, 1, out));
  float w[3 * 24] = {}, b[24] = {};
  EXPECT_ANY_THROW(conv.pack({w}, {b}, 24, 3, 1, 1));  // filters not a multiple of 16
}

}  // namespace
}  // namespace erlvlm::reward::kernels

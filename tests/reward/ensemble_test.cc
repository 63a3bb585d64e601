#include "erlvlm/reward/ensemble.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "conv_infer_kernel.h"
#include "erlvlm/core/system.h"
#include "kernel_level.h"
#include "test_util.h"

namespace erlvlm::reward {
namespace {
using erlvlm::testing::expect_error;
using erlvlm::testing::scratch_dir;

torch::Tensor random_images(int64_t n, int64_t size, uint64_t seed) {
  torch::manual_seed(seed);
  return torch::randint(0, 256, {n, 3, size, size}, torch::kInt64).to(torch::kUInt8);
}

TEST(ImageRewardNet, ShapeMatchesThePaper) {
  ImageRewardNet net(224);
  // 224 -> 74 -> 36 -> 17 -> 8: the head reads 128 * 8 * 8 features.
  EXPECT_EQ(net->head->weight.size(1), 128 * 8 * 8);
  EXPECT_EQ(net->conv1->weight.sizes(), (std::vector<int64_t>{16, 3, 5, 5}));
  EXPECT_EQ(net->conv4->weight.sizes(), (std::vector<int64_t>{128, 64, 3, 3}));
  auto out = net->forward(torch::rand({2, 3, 224, 224}));
  EXPECT_EQ(out.sizes(), (std::vector<int64_t>{2}));
  EXPECT_LT(out.abs().max().item<double>(), 1.0);  // tanh
}

TEST(ImageInput, GathersScalesAndTransposesLikeTheSeparateOps) {
  // Segments of 2 frames: [N=5, H=2, 3, 9, 7] (non-square, so height and width cannot swap).
  torch::manual_seed(3);
  auto segments = torch::randint(0, 256, {5, 2, 3, 9, 7}, torch::kInt64).to(torch::kUInt8);
  const std::vector<int64_t> rows{4, 0, 4};  // repeated rows, out of order
  auto got = image_input(segments, rows);
  auto expected = segments.index_select(0, torch::tensor(rows)).flatten(0, 1).to(torch::kFloat32) * (1.0 / 255.0);
  ASSERT_EQ(got.sizes(), (std::vector<int64_t>{6, 3, 9, 7}));
  EXPECT_TRUE(got.is_contiguous(torch::MemoryFormat::ChannelsLast));
  EXPECT_TRUE(torch::equal(got, expected));
  // Output row i * H + frame holds frame `frame` of segment rows[i].
  EXPECT_FLOAT_EQ(got[5][1][8][6].item<float>(), segments[4][1][1][8][6].item<uint8_t>() / 255.0f);
  expect_error([&] { image_input(segments, std::vector<int64_t>{5}); }, {"row 5 outside 0..4"});
  expect_error([&] { image_input(segments.to(torch::kFloat32), rows); }, {"expected uint8 images"});
}

TEST(RewardEnsemble, MeanOfMembersAndBatchedInferenceAgree) {
  NetSpec spec;
  spec.image_size = 64;
  RewardEnsemble ens(spec, 5);
  auto images = random_images(10, 64, 1);
  auto members = ens.all_member_rewards(images, 3);  // chunks of 3 frames
  ASSERT_EQ(members.sizes(), (std::vector<int64_t>{3, 10}));
  auto whole = ens.all_member_rewards(images, 256);
  EXPECT_TRUE(torch::allclose(members, whole, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(ens.mean_rewards(images), members.mean(0)));
  // Inference and the training path (autograd on) compute the same rewards.
  for (int64_t m = 0; m < ens.size(); ++m)
    EXPECT_TRUE(torch::allclose(ens.member_rewards(m, images).detach(), members[m], 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(members[0], members[1]));  // members initialised differently
}

TEST(ImageInput, Bf16IsTheFloatInputRoundedToNearestEven) {
  torch::manual_seed(4);
  auto frames = torch::randint(0, 256, {3, 3, 11, 13}, torch::kInt64).to(torch::kUInt8);
  torch::Tensor f32, bf16;
  image_input(frames, nullptr, 0, 3, f32);
  image_input(frames, nullptr, 0, 3, bf16, true, torch::kBFloat16);
  ASSERT_EQ(bf16.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(bf16.is_contiguous(torch::MemoryFormat::ChannelsLast));
  EXPECT_TRUE(torch::equal(bf16, f32.to(torch::kBFloat16)));  // torch's own conversion
}

// Down to a smaller size by area: a uniform frame stays uniform, every output is a weighted mean
// of the input pixels it overlaps (their weights summing to 1), and each input pixel, the last
// row's and column's included, moves some output.
TEST(ImageInput, ResizesByAreaAndEveryPixelCounts) {
  auto grey = torch::full({1, 3, 64, 64}, 51, torch::kUInt8);
  auto out = image_input(grey, std::vector<int64_t>{0}, 47);
  ASSERT_EQ(out.sizes(), (std::vector<int64_t>{1, 3, 47, 47}));
  EXPECT_TRUE(out.is_contiguous(torch::MemoryFormat::ChannelsLast));
  EXPECT_LT((out - 0.2).abs().max().item<double>(), 1e-6);
  // Torch's area interpolation (adaptive average pooling) agrees where its windows are the
  // exact overlaps: 64 -> 32 halves every axis.
  auto frames = random_images(2, 64, 13);
  auto halved = image_input(frames, std::vector<int64_t>{0, 1}, 32);
  auto expected = torch::avg_pool2d(frames.to(torch::kFloat32) / 255.0, 2);
  EXPECT_LT((halved - expected).abs().max().item<double>(), 1e-6);
  for (int64_t size : {47, 50, 63}) {
    auto ref = image_input(frames, std::vector<int64_t>{0}, size);
    for (const auto& [y, x] : std::vector<std::pair<int64_t, int64_t>>{{0, 0}, {63, 63}, {63, 17}, {31, 63}, {40, 40}}) {
      auto moved = frames.slice(0, 0, 1).clone();
      moved[0][1][y][x] = static_cast<uint8_t>(255 - moved[0][1][y][x].item<uint8_t>());
      EXPECT_FALSE(torch::equal(image_input(moved, std::vector<int64_t>{0}, size), ref)) << size << ": " << y << "," << x;
    }
  }
  torch::Tensor bf16, f32;
  image_input(frames, nullptr, 0, 2, f32, true, torch::kFloat32, 47);
  image_input(frames, nullptr, 0, 2, bf16, true, torch::kBFloat16, 47);
  EXPECT_TRUE(torch::equal(bf16, f32.to(torch::kBFloat16)));
  expect_error([&] { image_input(frames, std::vector<int64_t>{0}, 65); }, {"cannot be resized down to 65"});
}

// A model whose rewards spread over (-1, 1) like a trained one (a fresh head outputs ~0).
RewardEnsemble spread_ensemble(int64_t size) {
  NetSpec spec;
  spec.image_size = size;
  RewardEnsemble ens(spec, 9);
  torch::NoGradGuard g;
  for (auto& p : ens.parameters())
    if (p.dim() == 2) p.mul_(300.0);  // the heads
  return ens;
}

// The sizes whose every pixel the conv stack reads, and the size each other one is resized to:
// the covered size below it, which builds the same net (the same head), so a model saved at
// an uncovered size keeps its shapes.
TEST(RewardEnsemble, EveryImageSizeMapsToTheCoveredSizeBelowWithTheSameNet) {
  const std::vector<std::pair<int64_t, int64_t>> sizes{{47, 47}, {64, 47}, {70, 47}, {71, 71}, {84, 71},
                                                        {95, 95}, {96, 95}, {215, 215}, {224, 215}, {239, 239}};
  for (const auto& [size, covered] : sizes) {
    EXPECT_EQ(covered_image_size(size), covered) << size;
    EXPECT_EQ(ImageRewardNet(size)->head->weight.sizes(), ImageRewardNet(covered)->head->weight.sizes()) << size;
    // At a covered size the last input row and column reach the net's output; below the next
    // covered size the raw net (no resize) reads neither.
    torch::manual_seed(1);
    ImageRewardNet net(covered + 23);
    for (int64_t side : {covered, covered + 23}) {
      auto x = torch::rand({1, 3, side, side}).requires_grad_();
      net->forward(x).sum().backward();
      const auto reached = x.grad().abs().sum(0).sum(0);  // [side, side]
      EXPECT_EQ(reached[side - 1].sum().item<double>() > 0, side == covered) << side;
      EXPECT_EQ(reached.select(1, side - 1).sum().item<double>() > 0, side == covered) << side;
    }
  }
  expect_error([] { covered_image_size(46); }, {"image_size 46 is too small", "at least 47"});
}

// At sizes the strides do not cover (64 and 84 px: the quick presets' and a common one; 224,
// the paper's) a change of the last row or the last column alone moves every member's reward,
// in inference (in each precision this CPU runs) and in a fit's forward.
TEST(RewardEnsemble, TheLastRowAndColumnOfAnyImageSizeMoveTheReward) {
  for (int64_t size : {64, 84, 224}) {
    SCOPED_TRACE(std::to_string(size) + " px");
    auto ens = spread_ensemble(size);
    EXPECT_EQ(ens.input_size(), covered_image_size(size));
    auto base = random_images(1, size, 12);
    auto last_row = base.clone(), last_column = base.clone();
    last_row.select(2, size - 1).fill_(255);
    last_column.select(3, size - 1).fill_(255);
    const auto frames = torch::cat({base, last_row, last_column});
    std::vector<bool> precisions{false};
    if (cpu_has_native_bf16()) precisions.push_back(true);
    for (bool bf16 : precisions) {
      ens.set_inference_bf16(bf16);
      const auto r = ens.all_member_rewards(frames);  // [members, 3]
      for (int64_t m = 0; m < ens.size(); ++m) {
        EXPECT_NE(r[m][1].item<float>(), r[m][0].item<float>()) << "member " << m << " last row, bf16 " << bf16;
        EXPECT_NE(r[m][2].item<float>(), r[m][0].item<float>()) << "member " << m << " last column, bf16 " << bf16;
      }
    }
    ens.set_inference_bf16(false);
    const auto fit = ens.member_rewards(0, frames).detach();
    EXPECT_NE(fit[1].item<float>(), fit[0].item<float>());
    EXPECT_NE(fit[2].item<float>(), fit[0].item<float>());
  }
}

// An optimiser-like in-place change of the float weights: the heads' biases, conv1's filters
// (packed for all members at once by the hand-written nets) or a later layer's.
void change_weights(RewardEnsemble& ens, const std::string& change) {
  torch::NoGradGuard g;
  for (auto& p : ens.parameters()) {
    if (change == "head bias" && p.dim() == 1 && p.size(0) == 1) p.add_(0.5);
    if (change == "conv1" && p.dim() == 4 && p.size(1) == 3) p.mul_(-1.0);
    if (change == "conv4" && p.dim() == 4 && p.size(1) == 64) p.mul_(-1.0);
  }
}

// Float inference (every layer by hand on AVX-512 and AVX2 CPUs) gives the members' own forward
// (torch's convolutions) to float rounding, at batch 1 and in batches over one core or two, and
// follows optimiser-like in-place changes of the weights.
void expect_float_inference_is_the_nets_forward() {
  auto ens = spread_ensemble(96);
  auto images = random_images(64, 96, 6);
  auto forward = [&] {
    torch::NoGradGuard g;
    std::vector<torch::Tensor> rows;
    for (int64_t m = 0; m < ens.size(); ++m) rows.push_back(ens.member_rewards(m, images));
    return torch::stack(rows);
  };
  auto expected = forward();
  ASSERT_GT(expected.max().item<double>() - expected.min().item<double>(), 0.3);  // a real spread
  for (int threads : {1, 2}) {
    compute::set_compute_threads(threads);
    EXPECT_LT((ens.all_member_rewards(images, 16) - expected).abs().max().item<double>(), 2e-5) << threads;
    auto batch1 = ens.all_member_rewards(images.slice(0, 0, 1), 1);
    EXPECT_LT((batch1 - expected.slice(1, 0, 1)).abs().max().item<double>(), 2e-5) << threads;
  }
  for (std::string change : {"head bias", "conv1", "conv4"}) {
    auto before = ens.all_member_rewards(images);
    change_weights(ens, change);
    auto after = ens.all_member_rewards(images);
    EXPECT_GT((after - before).abs().mean().item<double>(), 0.02) << change;
    EXPECT_LT((after - forward()).abs().max().item<double>(), 2e-5) << change;
  }
}

TEST(RewardEnsemble, FloatInferenceIsTheNetsForwardAndFollowsTheWeights) { expect_float_inference_is_the_nets_forward(); }

// A reference frame (the loop gives the run's first) changes no reward by a bit, at batch 1 and
// in batches over one core or two, as the weights change, in either precision, and once
// forgotten; frames that differ from it in a patch or not at all, and wholly other ones.
TEST(RewardEnsemble, AReferenceFrameChangesNoReward) {
  if (kernels::level() < kernels::level_for(false)) GTEST_SKIP() << "no hand-written inference at this CPU level";
  auto ens = spread_ensemble(96);
  auto others = random_images(8, 96, 7);
  auto reference = others[0].clone();
  auto frames = reference.unsqueeze(0).repeat({24, 1, 1, 1});
  for (int64_t i = 0; i < 24; i += 3) {  // every third frame as the reference, the others patched
    const int64_t y = (i * 5) % 80, x = (i * 11) % 80;
    frames[i + 1].slice(1, y, y + 6).slice(2, x, x + 9).copy_(others[i / 3].slice(1, y, y + 6).slice(2, x, x + 9));
    frames[i + 2].copy_(others[i / 3]);
  }
  RewardEnsemble plain = spread_ensemble(96);
  auto expect_same = [&](const std::string& what) {
    for (int threads : {1, 2}) {
      compute::set_compute_threads(threads);
      auto want = plain.all_member_rewards(frames, 16), got = ens.all_member_rewards(frames, 16);
      EXPECT_TRUE(torch::equal(got, want)) << what << ", " << threads << " threads: "
                                           << (got - want).abs().max().item<double>();
      EXPECT_TRUE(torch::equal(ens.all_member_rewards(frames.slice(0, 1, 2), 1),
                               plain.all_member_rewards(frames.slice(0, 1, 2), 1)))
          << what << ", batch 1";
    }
  };
  ens.set_reference_frame(reference);
  expect_same("reference set");
  change_weights(ens, "conv1");
  change_weights(plain, "conv1");
  expect_same("after a change of conv1");
  if (cpu_has_native_bf16()) {
    ens.set_inference_bf16(true);
    plain.set_inference_bf16(true);
    expect_same("bf16");
    ens.set_inference_bf16(false);
    plain.set_inference_bf16(false);
  }
  ens.set_reference_frame(torch::Tensor());
  expect_same("reference forgotten");
  expect_error([&] { ens.set_reference_frame(others.slice(0, 0, 2)); }, {"reference frame must be uint8 [3, 96, 96]"});
}

// The AVX2 loops and head on any CPU with AVX2.
TEST(RewardEnsemble, FloatInferenceWithTheAvx2LoopsIsTheNetsForward) {
  if (kernels::level() < kernels::level_for(false)) GTEST_SKIP() << "no AVX2 at this CPU level";
  kernels::LevelCap avx2(CpuLevel::Avx2);
  expect_float_inference_is_the_nets_forward();
}

TEST(RewardEnsemble, Bf16InferenceStaysCloseToFloatAndFollowsTheWeights) {
  if (!cpu_has_native_bf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  auto ens = spread_ensemble(96);
  auto images = random_images(64, 96, 6);
  // Frames of a smooth brightness ramp too: rewards that differ by small steps keep their order.
  auto ramp = torch::arange(0, 64, torch::kInt64).mul(4).view({64, 1, 1, 1}).expand({64, 3, 96, 96});
  images = torch::cat({images, ramp.to(torch::kUInt8)});
  for (int threads : {1, 2}) {
    compute::set_compute_threads(threads);
    ens.set_inference_bf16(false);
    auto f32 = ens.all_member_rewards(images);
    ASSERT_GT(f32.max().item<double>() - f32.min().item<double>(), 0.5);  // a real spread
    ens.set_inference_bf16(true);
    auto bf16 = ens.all_member_rewards(images);
    auto batch1 = ens.all_member_rewards(images.slice(0, 0, 1), 1);
    EXPECT_LT((bf16 - f32).abs().max().item<double>(), 0.01) << threads << " threads";  // measured 0.003
    EXPECT_LT((bf16 - f32).abs().mean().item<double>(), 0.003) << threads << " threads";  // measured 5e-4
    EXPECT_LT((batch1[0][0] - f32[0][0]).abs().item<double>(), 0.03);
    // Pearson correlation of the ensemble means over the 128 frames.
    auto a = f32.mean(0) - f32.mean(), b = bf16.mean(0) - bf16.mean();
    EXPECT_GT((a * b).sum().item<double>() / (a.norm() * b.norm()).item<double>(), 0.999);
  }
  // Optimiser-like in-place changes of the float weights reach the packed bf16 nets while
  // they are on: the heads' biases, conv1's filters (packed for all members at once) and a
  // later layer's.
  for (std::string change : {"head bias", "conv1", "conv4"}) {
    ens.set_inference_bf16(true);
    auto before = ens.all_member_rewards(images);
    change_weights(ens, change);
    auto bf16_after = ens.all_member_rewards(images);
    ens.set_inference_bf16(false);  // drops the copy: the float reference
    auto f32_after = ens.all_member_rewards(images);
    EXPECT_GT((bf16_after - before).abs().mean().item<double>(), 0.02) << change;
    EXPECT_LT((bf16_after - f32_after).abs().max().item<double>(), 0.03) << change;
  }
}

TEST(RewardEnsemble, Bf16InferenceDrawsNoRandomNumbers) {
  if (!cpu_has_native_bf16()) GTEST_SKIP() << "no AVX512-BF16 on this CPU";
  auto ens = spread_ensemble(56);
  auto images = random_images(2, 56, 1);
  torch::manual_seed(11);
  auto expected = torch::rand({4});
  torch::manual_seed(11);
  ens.set_inference_bf16(true);
  ens.all_member_rewards(images);  // packs the bf16 nets
  EXPECT_TRUE(torch::equal(torch::rand({4}), expected));
}

TEST(RewardEnsemble, SaveLoadRoundTripGivesIdenticalRewards) {
  NetSpec spec;
  spec.image_size = 56;
  spec.ensemble_size = 2;
  RewardEnsemble ens(spec, 3);
  auto dir = scratch_dir("ensemble_roundtrip");
  ens.save(dir);
  RewardEnsemble back = RewardEnsemble::load(dir);
  EXPECT_EQ(back.size(), 2);
  EXPECT_EQ(back.spec().image_size, 56);
  auto images = random_images(4, 56, 2);
  EXPECT_TRUE(torch::equal(ens.all_member_rewards(images), back.all_member_rewards(images)));
}

TEST(RewardEnsemble, MlpVariantRoundTrips) {
  NetSpec spec;
  spec.kind = NetKind::Mlp;
  spec.input_dim = 43;
  RewardEnsemble ens(spec, 1);
  auto x = torch::randn({7, 43});
  auto r = ens.all_member_rewards(x);
  EXPECT_EQ(r.sizes(), (std::vector<int64_t>{3, 7}));
  auto dir = scratch_dir("ensemble_mlp");
  ens.save(dir);
  EXPECT_TRUE(torch::equal(RewardEnsemble::load(dir).all_member_rewards(x), r));
}

TEST(RewardEnsemble, LoadErrorsNameTheProblem) {
  expect_error([] { RewardEnsemble::load("/nonexistent/model"); }, {"/nonexistent/model", "model.yaml"});
  NetSpec spec;
  spec.image_size = 48;
  spec.ensemble_size = 1;
  auto dir = scratch_dir("ensemble_corrupt");
  RewardEnsemble(spec).save(dir);
  std::ofstream(dir + "/member_0.pt") << "garbage";
  expect_error([&] { RewardEnsemble::load(dir); }, {"member_0.pt"});
  std::filesystem::remove(dir + "/member_0.pt");
  expect_error([&] { RewardEnsemble::load(dir); }, {"member_0.pt", "missing"});
}

TEST(RewardEnsemble, TooSmallImagesAreRejected) {
  NetSpec spec;
  spec.image_size = 40;
  expect_error([&] { RewardEnsemble e(spec); }, {"image_size 40"});
}

}  // namespace
}  // namespace erlvlm::reward

#include "erlvlm/reward/ensemble.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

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

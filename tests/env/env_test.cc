// Behaviour of the MetaWorld tasks: experts, random policy, resets, observation layout,
// rewards and progress, state round trips, bad input.
#include <gtest/gtest.h>

#include <cmath>

#include "env_test_util.h"
#include "erlvlm/core/error.h"
#include "erlvlm/env/rollout.h"
#include "metaworld/reward_utils.h"
#include "metaworld/sawyer_env.h"

namespace erlvlm::env::testing {
namespace {

using metaworld::SawyerEnv;

class EnvTaskTest : public ::testing::TestWithParam<EnvCase> {};

int successes(Env& env, Policy policy, uint64_t seed) {
  RolloutOptions options;
  options.policy = policy;
  options.episodes = 10;
  options.seed = seed;
  const RolloutSummary summary = run_rollouts(env, options);
  int n = 0;
  for (const EpisodeSummary& e : summary.episodes) n += e.success;
  return n;
}

TEST_P(EnvTaskTest, ExpertSucceedsFromTheFixedStart) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam());
  EXPECT_GE(successes(*env, Policy::Expert, 0), 9);
}

TEST_P(EnvTaskTest, ExpertSucceedsFromRandomStarts) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam(), {"init=random"});
  EXPECT_GE(successes(*env, Policy::Expert, 100), 8);
}

// From ERL-VLM's fixed start the hand begins right next to the ball or the handle, so a
// uniform random policy sometimes succeeds there: over 40 episodes (both asset sources)
// we measured 0 % for sweep-into, 12 % for drawer-open and 40 % for soccer (docs/ENV.md).
// The bounds leave room for chance but stay far below the expert's 10 of 10.
TEST_P(EnvTaskTest, RandomPolicyRarelySucceeds) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam());
  const int bound = GetParam().task == "sweep-into" ? 1 : GetParam().task == "drawer-open" ? 3 : 7;
  EXPECT_LE(successes(*env, Policy::Random, 7), bound);
}

TEST_P(EnvTaskTest, ResetsRespectTheirRanges) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam(), {"init=random"});
  auto& sawyer = dynamic_cast<SawyerEnv&>(*env);
  const Space& space = sawyer.reset_space();
  std::vector<std::vector<double>> starts;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    env->reset(seed);
    const metaworld::Vec3& obj = sawyer.sim().obj_init;
    for (int i = 0; i < 2; ++i) {  // x, y come from the reset vector (z may be simulated)
      EXPECT_GE(obj[i], space.low[i]);
      EXPECT_LE(obj[i], space.high[i]);
    }
    starts.push_back({obj[0], obj[1]});
  }
  EXPECT_NE(starts[0], starts[1]) << "random starts should differ between seeds";
  const std::vector<double> first = env->reset(3);
  env->reset(4);
  EXPECT_EQ(env->reset(3), first) << "the same seed gives the same start";

  auto fixed = make_test_env(GetParam());
  EXPECT_EQ(fixed->reset(1), fixed->reset(2)) << "the fixed start ignores the seed";
}

// init=random-objects: the fixed start's hand (a handle moved aside nudges it by a few mm), the
// objects in MetaWorld's random ranges. The expert still solves sweep-into and drawer-open from
// there; in soccer the hand may start beside or past the ball, and the script fails most (docs/ENV.md).
TEST_P(EnvTaskTest, RandomObjectsKeepTheFixedHandStart) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam(), {"init=random-objects"});
  auto fixed = make_test_env(GetParam());
  auto random = make_test_env(GetParam(), {"init=random"});
  const std::vector<double> fixed_start = fixed->reset(0);
  const Space& space = dynamic_cast<SawyerEnv&>(*random).reset_space();
  EXPECT_EQ(dynamic_cast<SawyerEnv&>(*env).reset_space().low, space.low);
  std::vector<std::vector<double>> objects;
  for (uint64_t seed = 0; seed < 6; ++seed) {
    const std::vector<double> start = env->reset(seed);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(start[i], fixed_start[i], 0.01) << "hand coordinate " << i;
    const metaworld::Vec3& obj = dynamic_cast<SawyerEnv&>(*env).sim().obj_init;
    for (int i = 0; i < 2; ++i) {
      EXPECT_GE(obj[i], space.low[i]);
      EXPECT_LE(obj[i], space.high[i]);
    }
    objects.push_back({obj[0], obj[1]});
  }
  EXPECT_NE(objects[0], objects[1]) << "the objects' place should follow the seed";
  if (GetParam().task != "soccer") EXPECT_GE(successes(*env, Policy::Expert, 100), 8);
}

// Positions the observation should hold, read from the simulator by name.
TEST_P(EnvTaskTest, ObservationLayoutMatchesTheSimulator) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam());
  auto& sawyer = dynamic_cast<SawyerEnv&>(*env);
  const mjModel* m = sawyer.sim().m;
  const mjData* d = sawyer.sim().d;
  std::vector<double> obs = env->reset(0);
  ASSERT_EQ(obs.size(), 39u);
  ASSERT_EQ(env->observation_space().size(), 39u);
  ASSERT_EQ(env->action_space().size(), 4u);
  std::vector<double> previous(obs.begin(), obs.begin() + 18);
  EXPECT_EQ(std::vector<double>(obs.begin() + 18, obs.begin() + 36), previous) << "reset repeats the frame";
  for (int step = 0; step < 40; ++step) {
    obs = env->step(env->expert_action(obs)).observation;
    const int hand = mj_name2id(m, mjOBJ_BODY, "hand");
    for (int i = 0; i < 3; ++i) EXPECT_DOUBLE_EQ(obs[i], d->xpos[3 * hand + i]);
    const int left = mj_name2id(m, mjOBJ_BODY, "leftclaw"), right = mj_name2id(m, mjOBJ_BODY, "rightclaw");
    const double gap = std::hypot(d->xpos[3 * left] - d->xpos[3 * right], d->xpos[3 * left + 1] - d->xpos[3 * right + 1],
                                  d->xpos[3 * left + 2] - d->xpos[3 * right + 2]);
    EXPECT_NEAR(obs[3], std::min(gap / 0.1, 1.0), 1e-12);
    const double* object = nullptr;
    double object_offset_y = 0;
    if (GetParam().task == "sweep-into") object = d->xpos + 3 * mj_name2id(m, mjOBJ_BODY, "obj");
    if (GetParam().task == "soccer") object = d->xpos + 3 * mj_name2id(m, mjOBJ_BODY, "soccer_ball");
    if (GetParam().task == "drawer-open") {
      object = d->xpos + 3 * mj_name2id(m, mjOBJ_BODY, "drawer_link");
      object_offset_y = -0.16;  // the handle
    }
    ASSERT_NE(object, nullptr);
    EXPECT_DOUBLE_EQ(obs[4], object[0]);
    EXPECT_DOUBLE_EQ(obs[5], object[1] + object_offset_y);
    EXPECT_DOUBLE_EQ(obs[6], object[2]);
    const double quat_norm = std::sqrt(obs[7] * obs[7] + obs[8] * obs[8] + obs[9] * obs[9] + obs[10] * obs[10]);
    EXPECT_NEAR(quat_norm, 1.0, 1e-9);
    for (int i = 11; i < 18; ++i) EXPECT_EQ(obs[i], 0.0);
    for (int i = 0; i < 18; ++i) EXPECT_EQ(obs[18 + i], previous[i]) << "previous frame, index " << i;
    for (int i = 36; i < 39; ++i) EXPECT_EQ(obs[i], 0.0) << "the goal is hidden";
    previous.assign(obs.begin(), obs.begin() + 18);
  }
}

TEST_P(EnvTaskTest, RewardAndProgressRiseAlongTheExpertTrajectory) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam());
  std::vector<double> obs = env->reset(0);
  std::vector<double> rewards, progress;
  bool truncated = false;
  while (!truncated) {
    const StepResult& r = env->step(env->expert_action(obs));
    obs = r.observation;
    rewards.push_back(r.reward);
    progress.push_back(r.info.progress);
    truncated = r.truncated;
    EXPECT_FALSE(r.terminated);
  }
  ASSERT_EQ(rewards.size(), 500u) << "episodes last max_episode_steps";
  auto mean = [](const std::vector<double>& v, size_t from, size_t to) {
    double s = 0;
    for (size_t i = from; i < to; ++i) s += v[i];
    return s / (to - from);
  };
  EXPECT_GT(mean(rewards, 400, 500), mean(rewards, 0, 10) + 2.0);
  // Progress: drawer opening in metres; otherwise minus the object-to-goal distance.
  const double gain = GetParam().task == "drawer-open" ? 0.12 : 0.1;
  EXPECT_GT(progress.back(), progress.front() + gain);
}

TEST_P(EnvTaskTest, SetStateReproducesTheContinuation) {
  ERLVLM_SKIP_WITHOUT_ASSETS(GetParam());
  auto env = make_test_env(GetParam(), {"init=random"});
  std::vector<double> obs = env->reset(5);
  for (int i = 0; i < 25; ++i) obs = env->step(env->expert_action(obs)).observation;
  const std::vector<double> saved = env->state();
  const std::vector<double> saved_obs = obs;
  std::vector<std::vector<double>> later;
  for (int i = 0; i < 25; ++i) later.push_back(obs = env->step(env->expert_action(obs)).observation);

  auto other = make_test_env(GetParam(), {"init=random"});
  other->reset(99);  // a different episode, overwritten by set_state
  other->set_state(saved);
  EXPECT_EQ(other->elapsed_steps(), 25);
  obs = saved_obs;
  for (int i = 0; i < 25; ++i) {
    obs = other->step(other->expert_action(obs)).observation;
    EXPECT_EQ(obs, later[i]) << "step " << i << " after set_state";
  }
}

INSTANTIATE_TEST_SUITE_P(Tasks, EnvTaskTest, ::testing::ValuesIn(all_cases()), case_name);

// Figures from TASKS.md's 2.2.2 harness, which ran on MetaWorld's own XML files.
TEST(MetaworldReference, ResetStatesAndFirstRewards) {
  if (!have_metaworld_assets()) GTEST_SKIP() << "MetaWorld assets not found";
  struct Expected {
    const char* task;
    double hand[3], object[3], init_tcp[3], first_reward;
  };
  const Expected expected[] = {
      {"drawer-open", {0.0006, 0.7451, 0.1452}, {0, 0.7301, 0.0900}, {-0.00002, 0.74531, 0.10025}, 0.717},
      {"sweep-into", {-0.0121, 0.5362, 0.0948}, {0, 0.65, 0.0700}, {-0.01237, 0.53668, 0.04992}, 0.3135},
      {"soccer", {0.0066, 0.5629, 0.0463}, {0, 0.65, 0.030}, {0.0064, 0.5632, 0.0013}, 0.149},
  };
  const double left_pad[3] = {1.13550, 0.15214, 0.27071}, right_pad[3] = {1.13550, 0.16846, 0.36328};
  for (const Expected& e : expected) {
    auto env = make_test_env({e.task, "metaworld"});
    const std::vector<double> obs = env->reset(0);
    const metaworld::SawyerSim& sim = dynamic_cast<SawyerEnv&>(*env).sim();
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(obs[i], e.hand[i], 1e-3) << e.task << " hand " << i;
      EXPECT_NEAR(obs[4 + i], e.object[i], 1e-3) << e.task << " object " << i;
      EXPECT_NEAR(sim.init_tcp[i], e.init_tcp[i], 1e-4) << e.task << " init_tcp " << i;
      EXPECT_NEAR(sim.init_left_pad[i], left_pad[i], 1e-4);
      EXPECT_NEAR(sim.init_right_pad[i], right_pad[i], 1e-4);
    }
    EXPECT_NEAR(env->step({0, 0, 0, 0}).reward, e.first_reward, 5e-3) << e.task;
  }
}

TEST(EnvErrors, BadInputIsAClearError) {
  const ConfigSchema schema = env_config_schema();
  auto make = [&schema](std::vector<std::string> overrides) {
    return make_env(Config::resolve(schema, {}, overrides));
  };
  EXPECT_THROW(make({"task=pick-place"}), Error);
  EXPECT_THROW(make({"assets=metaworld:/nonexistent/folder"}), Error);
  EXPECT_THROW(make({"assets=somewhere"}), Error);
  EXPECT_THROW(make({"camera=no-such-camera"}), Error);
  EXPECT_THROW(make({"image_size=0"}), Error);
  EXPECT_EQ(make({"task=soccer-v2"})->task(), "soccer");

  auto env = make({"max_episode_steps=3"});
  EXPECT_THROW(env->step({0, 0, 0, 0}), Error) << "step before reset";
  env->reset(0);
  EXPECT_THROW(env->step({0, 0, 0}), Error);
  EXPECT_THROW(env->step({0, 0, 0, 0, 0}), Error);
  EXPECT_THROW(env->step({0, std::nan(""), 0, 0}), Error);
  EXPECT_THROW(env->expert_action({1, 2, 3}), Error);
  EXPECT_THROW(env->set_state({1, 2, 3}), Error);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(env->step({0, 0, 0, 0}).truncated, i == 2);
  EXPECT_THROW(env->step({0, 0, 0, 0}), Error) << "step past the end";
  try {
    make({"task=pick-place"});
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("pick-place"), std::string::npos);
  }
}

TEST(RewardUtils, ToleranceHamacherAndQuaternions) {
  using namespace metaworld;
  EXPECT_EQ(tolerance(0.5, 0, 1, 0.3), 1.0);
  EXPECT_NEAR(tolerance(1.3, 0, 1, 0.3), 0.1, 1e-12);   // 0.1 one margin out
  EXPECT_NEAR(tolerance(-0.3, 0, 1, 0.3), 0.1, 1e-12);
  EXPECT_EQ(tolerance(2, 0, 1, 0), 0.0);
  EXPECT_EQ(tolerance(2, 0, 1, -1), 0.0);  // negative margins are clamped to 0
  EXPECT_EQ(hamacher(0, 0), 0.0);
  EXPECT_NEAR(hamacher(1, 0.4), 0.4, 1e-12);
  EXPECT_NEAR(hamacher(0.5, 0.5), 1.0 / 3.0, 1e-12);

  const double identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  double q[4];
  matrix_to_xyzw(identity, q);
  EXPECT_NEAR(q[3], 1, 1e-12);
  const double half_turn_z[9] = {-1, 0, 0, 0, -1, 0, 0, 0, 1};  // 180 degrees about z
  matrix_to_xyzw(half_turn_z, q);
  EXPECT_NEAR(std::abs(q[2]), 1, 1e-12);
  const double quarter_x[9] = {1, 0, 0, 0, 0, -1, 0, 1, 0};  // +90 degrees about x
  matrix_to_xyzw(quarter_x, q);
  EXPECT_NEAR(q[0], std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(q[3], std::sqrt(0.5), 1e-12);
}

}  // namespace
}  // namespace erlvlm::env::testing

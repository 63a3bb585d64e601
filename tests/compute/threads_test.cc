#include "erlvlm/compute/threads.h"

#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <atomic>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

#include "../common/error_of.h"

namespace erlvlm::compute {
namespace {

TEST(RunPerCore, RunsEveryTaskOnceOnAsManyThreadsAsComputeThreads) {
  set_compute_threads(2);
  std::vector<std::atomic<int>> runs(7);
  std::mutex mutex;
  std::set<std::thread::id> threads;
  int omp_threads_in_task = 0;
  run_per_core(7, [&](int64_t t) {
    ++runs[t];
    std::lock_guard<std::mutex> lock(mutex);
    threads.insert(std::this_thread::get_id());
    omp_threads_in_task = std::max(omp_threads_in_task, at::get_num_threads());
  });
  for (const auto& r : runs) EXPECT_EQ(r.load(), 1);
  EXPECT_EQ(threads.size(), 2u);
  EXPECT_EQ(omp_threads_in_task, 1);   // one core a task
  EXPECT_EQ(at::get_num_threads(), 2);  // the caller's threads given back
}

TEST(RunPerCore, TasksSeeTheCallersGradModeAndTheirErrorsReachTheCaller) {
  set_compute_threads(2);
  std::vector<int> grad(2, -1);
  {
    torch::NoGradGuard no_grad;
    run_per_core(2, [&](int64_t t) { grad[t] = torch::GradMode::is_enabled(); });
  }
  EXPECT_EQ(grad, (std::vector<int>{0, 0}));
  EXPECT_THROW(run_per_core(2, [](int64_t t) { if (t == 1) throw std::runtime_error("task 1"); }),
               std::runtime_error);
  // A task's own run_per_core runs in order on its thread instead of waiting for busy helpers.
  std::atomic<int> inner{0};
  run_per_core(2, [&](int64_t) { run_per_core(3, [&](int64_t) { ++inner; }); });
  EXPECT_EQ(inner.load(), 6);
}

TEST(ComputeThreads, ZeroMeansEveryCoreAndOutOfRangeNamesTheKey) {
  EXPECT_EQ(resolve_compute_threads(0, 1024), static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  EXPECT_EQ(resolve_compute_threads(3, 1024), 3);
  const std::string msg = testing::error_of([] { resolve_compute_threads(-1, 1024, "threads"); });
  EXPECT_NE(msg.find("threads must be in 0..1024"), std::string::npos) << msg;
  EXPECT_NE(msg.find("got -1"), std::string::npos) << msg;
}

}  // namespace
}  // namespace erlvlm::compute

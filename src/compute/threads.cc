#include "erlvlm/compute/threads.h"

#include <ATen/Parallel.h>
#include <ATen/ThreadLocalState.h>
#include <dlfcn.h>

#include <algorithm>
#include <condition_variable>
#include <exception>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"

namespace erlvlm::compute {

// libgomp is loaded by libtorch: looked up, not linked.
void set_omp_threads(int threads) {
  using SetThreads = void (*)(int);
  static auto fn = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"));
  if (fn) fn(threads);
}

namespace {
int machine_cores() { return static_cast<int>(std::max(1u, std::thread::hardware_concurrency())); }
}  // namespace

void set_compute_threads(int threads, int blas_threads) {
  const int cores = machine_cores();
  if (threads <= 0) threads = cores;
  if (blas_threads == 0) blas_threads = cores;
  if (blas_threads < 0) blas_threads = 1;
  at::set_num_threads(threads);
  // One item per thread: each OpenMP thread, the caller among them, sets its own mode.
  at::parallel_for(0, threads, 1, [](int64_t, int64_t) { flush_subnormals_to_zero(); });
  using SetThreads = void (*)(int);
  if (auto fn = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads")))
    fn(blas_threads);
}

int resolve_compute_threads(int64_t threads, int64_t max_threads, const char* key) {
  if (threads < 0 || threads > max_threads)
    throw Error(std::string(key) + " must be in 0.." + std::to_string(max_threads) + " (0 = all cores), got " +
                std::to_string(threads));
  return threads == 0 ? machine_cores() : static_cast<int>(threads);
}

namespace {
// Persistent helper threads for run_per_core: a fresh std::thread per call cost a fit step dear
// (its oneDNN scratchpad and OpenMP state are per thread, allocated and faulted in anew).
class CoreWorkers {
 public:
  static CoreWorkers& instance() {
    static CoreWorkers* workers = new CoreWorkers;  // never destroyed: threads outlive main
    return *workers;
  }
  // Runs job(w) for w = 1..helpers on the helper threads; returns when all are done.
  void start(int64_t helpers, const std::function<void(int64_t)>* job) {
    std::unique_lock<std::mutex> lock(mutex_);
    while (static_cast<int64_t>(threads_.size()) < helpers) {
      const int64_t w = static_cast<int64_t>(threads_.size()) + 1;
      threads_.emplace_back([this, w] { loop(w); });
    }
    job_ = job;
    helpers_ = helpers;
    pending_ = helpers;
    ++generation_;
    wake_.notify_all();
  }
  void wait() {
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [&] { return pending_ == 0; });
    job_ = nullptr;
  }

 private:
  void loop(int64_t w) {
    at::get_num_threads();  // libtorch's lazy per-thread init first, or it overrides ours
    set_omp_threads(1);
    uint64_t seen = 0;
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return generation_ != seen; });
      seen = generation_;
      if (w > helpers_) continue;
      const auto* job = job_;
      lock.unlock();
      (*job)(w);
      lock.lock();
      if (--pending_ == 0) done_.notify_all();
    }
  }
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::vector<std::thread> threads_;
  const std::function<void(int64_t)>* job_ = nullptr;
  int64_t helpers_ = 0, pending_ = 0;
  uint64_t generation_ = 0;
};
thread_local bool in_run_per_core = false;
}  // namespace

void run_per_core(int64_t tasks, const std::function<void(int64_t)>& task) {
  const int64_t workers = in_run_per_core ? 1 : std::min<int64_t>(tasks, at::get_num_threads());
  if (workers <= 1) {
    for (int64_t t = 0; t < tasks; ++t) task(t);
    return;
  }
  static std::mutex one_caller;  // the helpers serve one call at a time
  std::lock_guard<std::mutex> caller(one_caller);
  std::vector<std::exception_ptr> errors(workers);
  const at::ThreadLocalState state;
  const std::function<void(int64_t)> work = [&](int64_t w) {
    const bool helper = w > 0;
    std::unique_ptr<at::ThreadLocalStateGuard> guard;
    if (helper) guard = std::make_unique<at::ThreadLocalStateGuard>(state);
    in_run_per_core = true;
    try {
      for (int64_t t = w; t < tasks; t += workers) task(t);
    } catch (...) {
      errors[w] = std::current_exception();
    }
    in_run_per_core = false;
  };
  auto& helpers = CoreWorkers::instance();
  helpers.start(workers - 1, &work);
  const int before = at::get_num_threads();
  set_omp_threads(1);
  work(0);
  set_omp_threads(before);
  helpers.wait();
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
}

}  // namespace erlvlm::compute

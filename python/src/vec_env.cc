#include "vec_env.h"

#include <algorithm>
#include <utility>

namespace erlvlm::python {

EnvPool::EnvPool(std::vector<std::unique_ptr<env::Env>> envs, int threads) : envs_(std::move(envs)) {
  const int cores = std::max(1u, std::thread::hardware_concurrency());
  if (threads <= 0) threads = cores;
  threads = std::min<int>(threads, static_cast<int>(envs_.size()));
  for (int t = 1; t < threads; ++t) workers_.emplace_back([this] { work(); });
}

EnvPool::~EnvPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  start_.notify_all();
  for (auto& w : workers_) w.join();
}

// Takes env indices until none is left (called with the lock not held).
void EnvPool::drain() {
  for (;;) {
    size_t i;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (next_ >= envs_.size()) return;
      i = next_++;
    }
    try {
      (*task_)(i);
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!error_) error_ = std::current_exception();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    if (++finished_ == envs_.size()) done_.notify_all();
  }
}

void EnvPool::work() {
  uint64_t seen = 0;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      start_.wait(lock, [&] { return stop_ || generation_ != seen; });
      if (stop_) return;
      seen = generation_;
    }
    drain();
  }
}

void EnvPool::run(const std::function<void(size_t)>& task) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    task_ = &task;
    next_ = finished_ = 0;
    error_ = nullptr;
    ++generation_;
  }
  start_.notify_all();
  drain();
  std::unique_lock<std::mutex> lock(mutex_);
  done_.wait(lock, [&] { return finished_ == envs_.size(); });
  task_ = nullptr;
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
}

}  // namespace erlvlm::python

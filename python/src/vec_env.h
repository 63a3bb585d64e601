#pragma once
// N environments stepped on a pool of threads that lives as long as the vector env (a thread
// start per step would cost more than a physics step).
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "erlvlm/env/env.h"

namespace erlvlm::python {

class EnvPool {
 public:
  // threads <= 0: one per env, at most the machine's cores.
  EnvPool(std::vector<std::unique_ptr<env::Env>> envs, int threads);
  ~EnvPool();
  EnvPool(const EnvPool&) = delete;
  EnvPool& operator=(const EnvPool&) = delete;

  size_t size() const { return envs_.size(); }
  env::Env& at(size_t i) { return *envs_[i]; }
  int threads() const { return static_cast<int>(workers_.size()) + 1; }

  // Runs task(i) for every env i, spread over the pool and the calling thread; returns when all
  // are done, rethrowing the first exception a task threw.
  void run(const std::function<void(size_t)>& task);

 private:
  void work();
  void drain();

  std::vector<std::unique_ptr<env::Env>> envs_;
  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable start_, done_;
  const std::function<void(size_t)>* task_ = nullptr;
  size_t next_ = 0, finished_ = 0;
  uint64_t generation_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;
};

}  // namespace erlvlm::python

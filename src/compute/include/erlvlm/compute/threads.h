#pragma once
// The process's compute threads: how many libtorch (OpenMP) and OpenBLAS use, and running
// independent tasks one core each. Process-wide, so every module (reward, rl, train) shares one
// policy.
#include <cstdint>
#include <functional>

namespace erlvlm::compute {

// Sets libtorch's intra-op (OpenMP) threads and OpenBLAS's own pool; 0 = all cores.
// Convolutions and the policies' sgemm (oneDNN, rl/dense.h) run on the OpenMP threads; torch's
// own float matrix products (an MLP reward net's) on OpenBLAS's. Giving both pools every core
// oversubscribes them (each spins while the other works): blas_threads < 0 means 1 (the default).
// Every OpenMP thread also treats subnormals as zero (flush_subnormals_to_zero, core/system.h).
void set_compute_threads(int threads, int blas_threads = -1);

// The calling thread's OpenMP threads alone (omp_set_num_threads; libtorch's own pools and
// OpenBLAS's left as they are): cheap enough to change around a single op.
void set_omp_threads(int threads);

// A thread count as a user gives it (0 = every core of this machine), checked against
// 0..max_threads; `key` names the setting in the error.
int resolve_compute_threads(int64_t threads, int64_t max_threads, const char* key = "threads");

// Runs task(0..tasks-1) with one core per task: with W = min(tasks, compute threads) > 1,
// W threads (the caller and W-1 persistent helpers) each run tasks with a single OpenMP thread.
// On a quiet machine this is as fast as 2 OpenMP threads per op; when the other core is busy
// (a concurrent build) OpenMP's per-op barriers stall a whole fit step while independent halves
// only lose the busy core's share (bench_reward's BM_FitStep). The caller's thread-local torch
// state (grad mode, inference mode) travels to the helpers; a task's exception is rethrown
// here. With 1 compute thread, or inside a task, the tasks run in order on the caller.
void run_per_core(int64_t tasks, const std::function<void(int64_t)>& task);

}  // namespace erlvlm::compute

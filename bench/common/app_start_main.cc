// main() of the benchmarks that time what the erlvlm app runs: memory set up as the app starts
// it (freed memory kept for reuse, large tensor blocks cached; apps/erlvlm.cc), subnormals
// flushed to zero.
#include <benchmark/benchmark.h>

#include "erlvlm/core/system.h"
#include "erlvlm/compute/cpu_memory.h"

int main(int argc, char** argv) {
  erlvlm::flush_subnormals_to_zero();
  erlvlm::keep_freed_memory_for_reuse();
  erlvlm::compute::cache_large_cpu_blocks();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}

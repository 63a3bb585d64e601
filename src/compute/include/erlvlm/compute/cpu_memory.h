#pragma once
// libtorch's CPU memory: large blocks kept and handed out again.

#include <cstddef>

namespace erlvlm::compute {

// Makes libtorch keep its freed CPU blocks of 1 MiB and more and reuse them for later tensors
// of about the same size (best fit, at most 1/8 larger), up to `max_cached_bytes` held back.
// Why: on a VM each fresh 4 KiB page costs a page fault, and glibc - even with
// keep_freed_memory_for_reuse() - fails to reuse a freed block for a same-size request now and
// then (libtorch asks for 64-byte-aligned memory; glibc's aligned path needs a little more than
// the freed block), so the heap grows and a training step page-faults hundreds of MB afresh
// (tests/compute/cpu_memory_test.cc; bench_reward's BM_FitStep). Call once at start-up, after
// keep_freed_memory_for_reuse().
void cache_large_cpu_blocks(std::size_t max_cached_bytes = std::size_t{4} << 30);

// What the cache holds now and how it has served, for benchmarks and tests.
struct CpuBlockCacheStats {
  std::size_t cached_bytes = 0;  // freed, held for reuse
  std::size_t reused = 0;        // allocations served from the cache
  std::size_t fresh = 0;         // large allocations that had to come from malloc
};
CpuBlockCacheStats cpu_block_cache_stats();

}  // namespace erlvlm::compute

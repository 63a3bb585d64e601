#include "erlvlm/compute/cpu_memory.h"

#include <c10/core/Allocator.h>
#include <c10/core/CPUAllocator.h>

#include <cstdlib>
#include <map>
#include <mutex>
#include <new>
#include <unordered_map>

namespace erlvlm::compute {
namespace {

constexpr std::size_t kMinCachedBlock = std::size_t{1} << 20;  // smaller ones: glibc does well
constexpr std::size_t kAlignment = 64;                          // what libtorch's allocator gives

class LargeBlockCache final : public c10::Allocator {
 public:
  LargeBlockCache(c10::Allocator* fallback, std::size_t max_cached)
      : fallback_(fallback), max_cached_(max_cached) {}

  c10::DataPtr allocate(std::size_t bytes) const override {
    if (bytes < kMinCachedBlock) return fallback_->allocate(bytes);
    void* block = take(bytes);
    if (!block) block = fresh(bytes);
    return {block, block, &give_back, c10::Device(c10::DeviceType::CPU)};
  }
  c10::DeleterFnPtr raw_deleter() const override { return &give_back; }

  static inline LargeBlockCache* instance = nullptr;  // the one installed (deleters find it)

  CpuBlockCacheStats stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
  }

 private:
  static void give_back(void* block) { instance->release(block); }

  // Best fit among the freed blocks, no more than 1/8 larger than asked for.
  void* take(std::size_t bytes) const {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = free_.lower_bound(bytes);
    if (it == free_.end() || it->first > bytes + bytes / 8) return nullptr;
    void* block = it->second;
    stats_.cached_bytes -= it->first;
    live_[block] = it->first;
    free_.erase(it);
    ++stats_.reused;
    return block;
  }

  void* fresh(std::size_t bytes) const {
    void* block = nullptr;
    if (posix_memalign(&block, kAlignment, bytes) != 0) {
      drop_cache();  // out of memory: give every cached block back and try once more
      if (posix_memalign(&block, kAlignment, bytes) != 0) throw std::bad_alloc();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    live_[block] = bytes;
    ++stats_.fresh;
    return block;
  }

  void release(void* block) const {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = live_.find(block);
    if (it == live_.end()) {  // not ours (cannot happen: small blocks have their own deleter)
      std::free(block);
      return;
    }
    const std::size_t bytes = it->second;
    live_.erase(it);
    if (stats_.cached_bytes + bytes > max_cached_) {
      std::free(block);
      return;
    }
    free_.emplace(bytes, block);
    stats_.cached_bytes += bytes;
  }

  void drop_cache() const {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto& [bytes, block] : free_) std::free(block);
    free_.clear();
    stats_.cached_bytes = 0;
  }

  c10::Allocator* fallback_;
  const std::size_t max_cached_;
  mutable std::mutex mutex_;
  mutable std::multimap<std::size_t, void*> free_;
  mutable std::unordered_map<void*, std::size_t> live_;
  mutable CpuBlockCacheStats stats_;
};

}  // namespace

void cache_large_cpu_blocks(std::size_t max_cached_bytes) {
  static std::once_flag once;
  std::call_once(once, [&] {
    // Never destroyed: tensors freed during static destruction still find it.
    auto* cache = new LargeBlockCache(c10::GetCPUAllocator(), max_cached_bytes);
    LargeBlockCache::instance = cache;
    c10::SetCPUAllocator(cache, /*priority=*/100);
  });
}

CpuBlockCacheStats cpu_block_cache_stats() {
  auto* cache = dynamic_cast<LargeBlockCache*>(c10::GetCPUAllocator());
  return cache ? cache->stats() : CpuBlockCacheStats{};
}

}  // namespace erlvlm::compute

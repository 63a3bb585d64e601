#pragma once
// A std::vector whose data starts on a 64-byte cache line, for the hand-written kernels' packed
// weights and activations. Why: they load and store whole 64-byte vectors, and glibc's malloc
// aligns to 16 bytes only, so a buffer may start off a line, and then every such access spans
// two. Measured on a Skylake-SP VM, conv3's and conv4's inference slowed with their weights off
// a line (docs/LOG.md); where a run's buffers fell was chance.
#include <cstddef>
#include <new>
#include <vector>

namespace erlvlm {

template <typename T>
struct CacheLineAllocator {
  using value_type = T;
  static constexpr std::align_val_t kAlignment{64};

  CacheLineAllocator() = default;
  template <typename U>
  CacheLineAllocator(const CacheLineAllocator<U>&) {}

  T* allocate(std::size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), kAlignment)); }
  void deallocate(T* p, std::size_t) { ::operator delete(p, kAlignment); }

  template <typename U>
  bool operator==(const CacheLineAllocator<U>&) const { return true; }
  template <typename U>
  bool operator!=(const CacheLineAllocator<U>&) const { return false; }
};

template <typename T>
using CacheAlignedVector = std::vector<T, CacheLineAllocator<T>>;

}  // namespace erlvlm

#include "erlvlm/train/frame_store.h"

#include <ATen/Parallel.h>
#include <zstd.h>

#include "erlvlm/core/error.h"

namespace erlvlm::train {

CompressedFrames::CompressedFrames(int64_t capacity, int64_t frame_bytes, int level)
    : frame_bytes_(frame_bytes), level_(level), cctx_(ZSTD_createCCtx()), slots_(capacity) {
  if (!cctx_) throw Error("frame store: cannot create a zstd context");
}

CompressedFrames::~CompressedFrames() { ZSTD_freeCCtx(static_cast<ZSTD_CCtx*>(cctx_)); }

void CompressedFrames::check_slot(int64_t slot) const {
  if (slot < 0 || slot >= capacity())
    throw Error("frame store: slot " + std::to_string(slot) + " outside 0.." + std::to_string(capacity() - 1));
}

void CompressedFrames::put(int64_t slot, const uint8_t* frame) {
  check_slot(slot);
  std::string& out = slots_[slot];
  compressed_bytes_ -= static_cast<int64_t>(out.size());
  // The slot's string keeps its allocation between overwrites (same-size frames, similar sizes).
  out.resize(ZSTD_compressBound(static_cast<size_t>(frame_bytes_)));
  const size_t n = ZSTD_compressCCtx(static_cast<ZSTD_CCtx*>(cctx_), out.data(), out.size(), frame,
                                     static_cast<size_t>(frame_bytes_), level_);
  if (ZSTD_isError(n)) {
    out.clear();
    throw Error(std::string("frame store: zstd compression failed: ") + ZSTD_getErrorName(n));
  }
  out.resize(n);
  compressed_bytes_ += static_cast<int64_t>(n);
}

void CompressedFrames::get(int64_t slot, uint8_t* frame) const {
  check_slot(slot);
  const std::string& in = slots_[slot];
  if (in.empty()) throw Error("frame store: slot " + std::to_string(slot) + " holds no frame");
  // One decompression context per thread: relabelling may decode on several cores.
  thread_local struct Context {
    ZSTD_DCtx* dctx = ZSTD_createDCtx();
    ~Context() { ZSTD_freeDCtx(dctx); }
  } context;
  const size_t n = ZSTD_decompressDCtx(context.dctx, frame, static_cast<size_t>(frame_bytes_), in.data(), in.size());
  if (ZSTD_isError(n) || n != static_cast<size_t>(frame_bytes_))
    throw Error("frame store: slot " + std::to_string(slot) + " does not decompress to a frame");
}

void CompressedFrames::get_many(const int64_t* slots, int64_t count, uint8_t* out) const {
  at::parallel_for(0, count, 16, [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i) get(slots[i], out + i * frame_bytes_);
  });
}

bool CompressedFrames::has(int64_t slot) const {
  check_slot(slot);
  return !slots_[slot].empty();
}

}  // namespace erlvlm::train

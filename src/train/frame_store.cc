#include "erlvlm/train/frame_store.h"

#include <ATen/Parallel.h>
#include <zstd.h>

#include "erlvlm/core/error.h"

namespace erlvlm::train {

CompressedFrames::CompressedFrames(int64_t capacity, int64_t frame_bytes, int level)
    : frame_bytes_(frame_bytes), cctx_(ZSTD_createCCtx()), slots_(capacity) {
  auto* cctx = static_cast<ZSTD_CCtx*>(cctx_);
  if (!cctx || ZSTD_isError(ZSTD_CCtx_setParameter(cctx, ZSTD_c_compressionLevel, level))) {
    ZSTD_freeCCtx(cctx);
    throw Error("frame store: cannot create a zstd context at level " + std::to_string(level));
  }
}

CompressedFrames::~CompressedFrames() { ZSTD_freeCCtx(static_cast<ZSTD_CCtx*>(cctx_)); }

void CompressedFrames::check_slot(int64_t slot) const {
  if (slot < 0 || slot >= capacity())
    throw Error("frame store: slot " + std::to_string(slot) + " outside 0.." + std::to_string(capacity() - 1));
}

void CompressedFrames::put(int64_t slot, const uint8_t* frame) {
  check_slot(slot);
  if (reference_.empty()) reference_.assign(frame, frame + frame_bytes_);
  // Compressed into scratch first: a slot sized to zstd's bound would keep that capacity
  // (~frame_bytes) for good.
  scratch_.resize(ZSTD_compressBound(static_cast<size_t>(frame_bytes_)));
  auto* cctx = static_cast<ZSTD_CCtx*>(cctx_);
  // A prefix is referenced for one frame only, so it is set again each time; it is hashed
  // anew each time too (a ZSTD_CDict would keep its tables, but only the experimental API
  // builds one that is surely raw content). Even so it is faster than compressing without a
  // prefix (bench_train's BM_CompressFrame).
  size_t n = ZSTD_CCtx_refPrefix(cctx, reference_.data(), reference_.size());
  if (!ZSTD_isError(n))
    n = ZSTD_compress2(cctx, scratch_.data(), scratch_.size(), frame, static_cast<size_t>(frame_bytes_));
  if (ZSTD_isError(n)) throw Error(std::string("frame store: zstd compression failed: ") + ZSTD_getErrorName(n));
  std::string& out = slots_[slot];
  compressed_bytes_ += static_cast<int64_t>(n) - static_cast<int64_t>(out.size());
  out.assign(scratch_.data(), n);  // keeps its allocation when the new frame is no larger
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
  size_t n = ZSTD_DCtx_refPrefix(context.dctx, reference_.data(), reference_.size());
  if (!ZSTD_isError(n))
    n = ZSTD_decompressDCtx(context.dctx, frame, static_cast<size_t>(frame_bytes_), in.data(), in.size());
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

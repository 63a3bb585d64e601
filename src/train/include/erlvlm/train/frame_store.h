#pragma once
// The rendered frames the reward model needs, one per replay slot, kept zstd-compressed.
//
// The camera is fixed, so most of every frame repeats the first one (table, walls, the objects
// at rest): each frame is compressed with the store's first frame as zstd's reference prefix
// (the raw-content dictionary of `zstd --patch-from`), so only what moved is encoded: a frame
// takes a few KB instead of its 147 KB raw at 224 px, lossless, and decodes faster than one
// compressed alone (bench_train's BM_CompressFrame / BM_DecompressFrame; docs/PERFORMANCE.md).
// The reference's 200,000-frame buffer (30 GB raw) thus fits in well under 2 GB, and
// relabelling reads frames instead of re-rendering them (bench_env's BM_Render).

#include <cstdint>
#include <string>
#include <vector>

namespace erlvlm::train {

class CompressedFrames {
 public:
  CompressedFrames(int64_t capacity, int64_t frame_bytes, int level = 1);
  ~CompressedFrames();
  CompressedFrames(const CompressedFrames&) = delete;
  CompressedFrames& operator=(const CompressedFrames&) = delete;

  int64_t capacity() const { return static_cast<int64_t>(slots_.size()); }
  int64_t frame_bytes() const { return frame_bytes_; }
  void put(int64_t slot, const uint8_t* frame);  // compresses `frame_bytes` bytes into the slot
  void get(int64_t slot, uint8_t* frame) const;  // safe from several threads at once
  // The frames of `count` slots into `out` (count * frame_bytes bytes, slot i's at
  // i * frame_bytes), decoded on every compute thread (torch's; on this thread alone when
  // called inside a parallel region).
  void get_many(const int64_t* slots, int64_t count, uint8_t* out) const;
  bool has(int64_t slot) const;
  int64_t compressed_bytes() const { return compressed_bytes_; }  // held now, all slots (not the reference)

 private:
  void check_slot(int64_t slot) const;
  int64_t frame_bytes_;
  void* cctx_;  // ZSTD_CCtx, reused across put()
  std::vector<char> scratch_;       // put()'s output before it is copied to its slot
  std::vector<uint8_t> reference_;  // the first frame put, raw: every slot is coded against it
  std::vector<std::string> slots_;
  int64_t compressed_bytes_ = 0;
};

}  // namespace erlvlm::train

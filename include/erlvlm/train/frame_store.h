#pragma once
// The rendered frames the reward model needs, one per replay slot, kept zstd-compressed.
//
// A 224x224 MetaWorld frame (147 KB raw) compresses losslessly to 20-23 KB at zstd level 1
// (0.2 ms; decompression ~0.1 ms), so the reference's 200,000-frame buffer takes ~4.5 GB instead
// of 30 GB, and relabelling reads frames instead of re-rendering them (~6 ms each here).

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
  int64_t compressed_bytes() const { return compressed_bytes_; }  // held now, all slots

 private:
  void check_slot(int64_t slot) const;
  int64_t frame_bytes_;
  int level_;
  void* cctx_;  // ZSTD_CCtx, reused across put()
  std::vector<std::string> slots_;
  int64_t compressed_bytes_ = 0;
};

}  // namespace erlvlm::train

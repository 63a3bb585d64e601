#pragma once
// 8-bit RGB images: decoding (PNG, JPEG), PNG encoding and writing, and resizing.
#include <cstdint>
#include <string>
#include <vector>

namespace erlvlm {

struct Image {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> pixels;  // row-major, top row first, RGB interleaved (3 bytes a pixel)

  Image() = default;
  Image(int w, int h) : width(w), height(h), pixels(static_cast<size_t>(w) * h * 3, 0) {}
  uint8_t* at(int x, int y) { return &pixels[(static_cast<size_t>(y) * width + x) * 3]; }
  const uint8_t* at(int x, int y) const { return &pixels[(static_cast<size_t>(y) * width + x) * 3]; }
  bool empty() const { return pixels.empty(); }
};

// The most pixels a decoded image may have (120 MB as RGB), checked from its header before
// decoding, so that a small file declaring a huge image is refused instead of filling memory.
constexpr int64_t kMaxImagePixels = 40'000'000;

// Decodes PNG or JPEG (any channel count, converted to RGB). Throws Error naming `path`: a
// missing file or one that is not a regular file, over kMaxImageFileBytes, undecodable, or
// over kMaxImagePixels.
Image load_image(const std::string& path);
Image decode_image(const std::vector<uint8_t>& bytes, const std::string& origin);
std::vector<uint8_t> encode_png(const Image& image);
void save_png(const std::string& path, const Image& image);

// Area-averaging when shrinking, bilinear when enlarging; a no-op copy at the same size.
Image resize_image(const Image& image, int width, int height);
// The square [top, top + size) x [left, left + size) of `image`; throws Error outside it.
Image crop_square(const Image& image, int top, int left, int size);

}  // namespace erlvlm

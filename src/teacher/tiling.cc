#include "erlvlm/teacher/tiling.h"

#include <algorithm>
#include <string>

#include "erlvlm/core/error.h"

namespace erlvlm::teacher {

namespace {

// A 3x5 bitmap font: digits and 'T'; each row is 3 bits, the high bit on the left.
const unsigned char* glyph(char c) {
  static const unsigned char digits[10][5] = {
      {7, 5, 5, 5, 7}, {2, 6, 2, 2, 7}, {7, 1, 7, 4, 7}, {7, 1, 7, 1, 7}, {5, 5, 7, 1, 1},
      {7, 4, 7, 1, 7}, {7, 4, 7, 5, 7}, {7, 1, 1, 1, 1}, {7, 5, 7, 5, 7}, {7, 5, 7, 1, 7}};
  static const unsigned char t[5] = {7, 2, 2, 2, 2};
  if (c >= '0' && c <= '9') return digits[c - '0'];
  return t;
}

void fill(Image& img, int x0, int y0, int w, int h, uint8_t v) {
  for (int y = std::max(0, y0); y < std::min(img.height, y0 + h); ++y)
    for (int x = std::max(0, x0); x < std::min(img.width, x0 + w); ++x) {
      uint8_t* p = img.at(x, y);
      p[0] = p[1] = p[2] = v;
    }
}

void draw_label(Image& img, int x0, int y0, const std::string& text, int scale) {
  int pad = scale;
  int w = static_cast<int>(text.size()) * 4 * scale - scale + 2 * pad;
  int h = 5 * scale + 2 * pad;
  fill(img, x0, y0, w, h, 0);
  for (size_t i = 0; i < text.size(); ++i) {
    const unsigned char* g = glyph(text[i]);
    for (int row = 0; row < 5; ++row)
      for (int col = 0; col < 3; ++col)
        if (g[row] & (4 >> col))
          fill(img, x0 + pad + (static_cast<int>(i) * 4 + col) * scale, y0 + pad + row * scale,
               scale, scale, 255);
  }
}

}  // namespace

Image tile_frames(const std::vector<Image>& frames, int columns, int first_timestep) {
  if (frames.empty()) throw Error("tile_frames: a segment has no frames");
  const int n = static_cast<int>(frames.size());
  const int cols = std::clamp(columns, 1, n);
  const int rows = (n + cols - 1) / cols;
  const int fw = frames[0].width, fh = frames[0].height;
  const int gap = 4;
  Image out(cols * fw + (cols - 1) * gap, rows * fh + (rows - 1) * gap);
  std::fill(out.pixels.begin(), out.pixels.end(), 255);
  const int scale = std::max(2, fh / 56);
  for (int i = 0; i < n; ++i) {
    Image f = (frames[i].width == fw && frames[i].height == fh) ? frames[i]
                                                                 : resize_image(frames[i], fw, fh);
    int x0 = (i % cols) * (fw + gap), y0 = (i / cols) * (fh + gap);
    for (int y = 0; y < fh; ++y)
      std::copy(f.at(0, y), f.at(0, y) + fw * 3, out.at(x0, y0 + y));
    draw_label(out, x0, y0, "T" + std::to_string(first_timestep + i), scale);
  }
  return out;
}

}  // namespace erlvlm::teacher

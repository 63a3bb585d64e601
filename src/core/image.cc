#include "erlvlm/core/image.h"

#include <stb/stb_image.h>
#include <stb/stb_image_write.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"

namespace erlvlm {

namespace {

std::string stb_reason() {
  const char* reason = stbi_failure_reason();
  return reason ? reason : "unknown format";
}

Image decode(const uint8_t* bytes, size_t length, const std::string& origin) {
  if (length == 0) throw Error(origin + ": image file is empty");
  if (length > static_cast<size_t>(std::numeric_limits<int>::max()))
    throw Error(origin + ": image data too large to decode");
  const int size = static_cast<int>(length);
  int w = 0, h = 0, channels = 0;
  // Read the header first: a small compressed file can declare a huge image (a zlib bomb).
  if (!stbi_info_from_memory(bytes, size, &w, &h, &channels))
    throw Error(origin + ": cannot decode image (" + stb_reason() + ")");
  if (w <= 0 || h <= 0 || static_cast<int64_t>(w) * h > kMaxImagePixels)
    throw Error(origin + ": image of " + std::to_string(w) + "x" + std::to_string(h) +
                " pixels, over the limit of " + std::to_string(kMaxImagePixels) + " pixels");
  unsigned char* data = stbi_load_from_memory(bytes, size, &w, &h, &channels, 3);
  if (!data) {
    throw Error(origin + ": cannot decode image (" + stb_reason() + ")");
  }
  Image img(w, h);
  std::copy(data, data + static_cast<size_t>(w) * h * 3, img.pixels.begin());
  stbi_image_free(data);
  return img;
}

}  // namespace

Image decode_image(const std::vector<uint8_t>& bytes, const std::string& origin) {
  return decode(bytes.data(), bytes.size(), origin);
}

Image load_image(const std::string& path) {
  const std::string bytes = read_regular_file(path, kMaxImageFileBytes, "image file");
  return decode(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), path);
}

std::vector<uint8_t> encode_png(const Image& image) {
  std::vector<uint8_t> out;
  auto sink = [](void* ctx, void* data, int size) {
    auto* v = static_cast<std::vector<uint8_t>*>(ctx);
    v->insert(v->end(), static_cast<uint8_t*>(data), static_cast<uint8_t*>(data) + size);
  };
  if (!stbi_write_png_to_func(sink, &out, image.width, image.height, 3, image.pixels.data(),
                              image.width * 3)) {
    throw Error("cannot encode a " + std::to_string(image.width) + "x" +
                std::to_string(image.height) + " image as PNG");
  }
  return out;
}

void save_png(const std::string& path, const Image& image) {
  auto bytes = encode_png(image);
  write_file_atomic(path, std::string(bytes.begin(), bytes.end()));
}

Image resize_image(const Image& src, int width, int height) {
  if (width <= 0 || height <= 0) throw Error("resize to a non-positive size");
  if (src.width == width && src.height == height) return src;
  Image dst(width, height);
  const double sx = static_cast<double>(src.width) / width;
  const double sy = static_cast<double>(src.height) / height;
  if (sx >= 1.0 && sy >= 1.0) {
    // Area average: each destination pixel is the mean of the source rectangle it covers,
    // with fractional weights at the edges (no aliasing when shrinking 480 -> 224, say).
    for (int y = 0; y < height; ++y) {
      double y0 = y * sy, y1 = (y + 1) * sy;
      for (int x = 0; x < width; ++x) {
        double x0 = x * sx, x1 = (x + 1) * sx;
        double acc[3] = {0, 0, 0}, wsum = 0;
        for (int yy = static_cast<int>(y0); yy < std::min<int>(src.height, std::ceil(y1)); ++yy) {
          double wy = std::min<double>(yy + 1, y1) - std::max<double>(yy, y0);
          for (int xx = static_cast<int>(x0); xx < std::min<int>(src.width, std::ceil(x1)); ++xx) {
            double w = wy * (std::min<double>(xx + 1, x1) - std::max<double>(xx, x0));
            const uint8_t* p = src.at(xx, yy);
            acc[0] += w * p[0], acc[1] += w * p[1], acc[2] += w * p[2];
            wsum += w;
          }
        }
        uint8_t* q = dst.at(x, y);
        for (int c = 0; c < 3; ++c) q[c] = static_cast<uint8_t>(std::lround(acc[c] / wsum));
      }
    }
    return dst;
  }
  // Bilinear with pixel centres aligned.
  for (int y = 0; y < height; ++y) {
    double fy = std::clamp((y + 0.5) * sy - 0.5, 0.0, src.height - 1.0);
    int y0 = static_cast<int>(fy), y1 = std::min(y0 + 1, src.height - 1);
    double ty = fy - y0;
    for (int x = 0; x < width; ++x) {
      double fx = std::clamp((x + 0.5) * sx - 0.5, 0.0, src.width - 1.0);
      int x0 = static_cast<int>(fx), x1 = std::min(x0 + 1, src.width - 1);
      double tx = fx - x0;
      uint8_t* q = dst.at(x, y);
      for (int c = 0; c < 3; ++c) {
        double top = src.at(x0, y0)[c] * (1 - tx) + src.at(x1, y0)[c] * tx;
        double bot = src.at(x0, y1)[c] * (1 - tx) + src.at(x1, y1)[c] * tx;
        q[c] = static_cast<uint8_t>(std::lround(top * (1 - ty) + bot * ty));
      }
    }
  }
  return dst;
}

Image crop_square(const Image& image, int top, int left, int size) {
  if (top < 0 || left < 0 || size < 1 || top + size > image.height || left + size > image.width)
    throw Error("crop " + std::to_string(size) + "x" + std::to_string(size) + " at row " + std::to_string(top) +
                ", column " + std::to_string(left) + " lies outside the " + std::to_string(image.width) + "x" +
                std::to_string(image.height) + " image");
  Image out(size, size);
  for (int y = 0; y < size; ++y) std::memcpy(out.at(0, y), image.at(left, top + y), static_cast<size_t>(size) * 3);
  return out;
}

}  // namespace erlvlm

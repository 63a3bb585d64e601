#include "erlvlm/core/image.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "erlvlm/core/error.h"
#include "erlvlm/core/system.h"
#include "fuzz_mutator.h"
#include "hostile_input.h"

namespace erlvlm {
namespace {

TEST(Image, PngRoundTripKeepsPixels) {
  Image img(5, 3);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 5; ++x) img.at(x, y)[0] = x * 50, img.at(x, y)[1] = y * 100, img.at(x, y)[2] = 7;
  auto dir = std::filesystem::temp_directory_path();
  auto path = (dir / "erlvlm_img_test.png").string();
  save_png(path, img);
  Image back = load_image(path);
  EXPECT_EQ(back.width, 5);
  EXPECT_EQ(back.height, 3);
  EXPECT_EQ(back.pixels, img.pixels);
}

TEST(Image, ResizeAveragesAreasAndKeepsOrientation) {
  Image img(4, 4);  // left half black, right half white; top row red marker
  for (int y = 0; y < 4; ++y)
    for (int x = 2; x < 4; ++x) img.at(x, y)[0] = img.at(x, y)[1] = img.at(x, y)[2] = 200;
  Image small = resize_image(img, 2, 2);
  EXPECT_EQ(small.at(0, 0)[0], 0);
  EXPECT_EQ(small.at(1, 1)[0], 200);
  Image odd = resize_image(img, 1, 1);
  EXPECT_EQ(odd.at(0, 0)[1], 100);
  Image big = resize_image(small, 8, 8);
  EXPECT_LT(big.at(0, 4)[0], big.at(7, 4)[0]);
}

TEST(Image, CropSquareCutsTheRowsAndColumnsAsked) {
  Image image(5, 4);
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 5; ++x) image.at(x, y)[0] = static_cast<uint8_t>(10 * y + x);
  const Image c = crop_square(image, 1, 2, 3);
  ASSERT_EQ(c.width, 3);
  ASSERT_EQ(c.height, 3);
  EXPECT_EQ(c.at(0, 0)[0], 12);  // row 1, column 2
  EXPECT_EQ(c.at(2, 2)[0], 34);
  EXPECT_THROW(crop_square(image, 2, 2, 3), Error);  // rows 2..4 of 4
}

TEST(Image, UnreadableFilesAreNamed) {
  auto path = (std::filesystem::temp_directory_path() / "erlvlm_not_a.png").string();
  std::ofstream(path) << "this is not a png";
  try {
    load_image(path);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
  }
  EXPECT_THROW(load_image("/nonexistent/img.png"), Error);
}

uint32_t crc32(const std::string& bytes) {
  uint32_t crc = 0xffffffffu;
  for (unsigned char b : bytes) {
    crc ^= b;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

std::string be32(uint32_t v) {
  return {static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8),
          static_cast<char>(v)};
}

std::string chunk(const std::string& type, const std::string& data) {
  return be32(static_cast<uint32_t>(data.size())) + type + data + be32(crc32(type + data));
}

// A valid PNG header declaring a width x height RGB image, then a few bytes of pixel data:
// what a zlib bomb looks like up to the point where a decoder allocates the image.
std::string png_declaring(uint32_t width, uint32_t height) {
  const std::string ihdr = be32(width) + be32(height) + std::string("\x08\x02\x00\x00\x00", 5);
  // zlib of 4 zero bytes: one row of a 1x1 image (filter byte + RGB)
  const std::string idat("\x78\x9c\x63\x60\x60\x60\x00\x00\x00\x04\x00\x01", 12);
  return std::string("\x89PNG\r\n\x1a\n", 8) + chunk("IHDR", ihdr) + chunk("IDAT", idat) +
         chunk("IEND", "");
}

TEST(Image, HugeDeclaredSizeIsRefusedBeforeDecoding) {
  auto dir = hostile::fresh_dir("image_bomb");
  const std::string bomb = png_declaring(16000, 16000);
  std::ofstream(dir + "/bomb.png", std::ios::binary) << bomb;
  hostile::expect_error_quickly([&] { load_image(dir + "/bomb.png"); },
                                {dir + "/bomb.png", "16000x16000", "over the limit"});
  hostile::expect_error_quickly(
      [&] { decode_image(std::vector<uint8_t>(bomb.begin(), bomb.end()), "upload"); },
      {"upload: image of 16000x16000 pixels"});
  // The crafted header itself is sound: a small image in the same form gets past it.
  const std::string small = png_declaring(1, 1);
  Image one = decode_image(std::vector<uint8_t>(small.begin(), small.end()), "small");
  EXPECT_EQ(one.width, 1);
}

TEST(Image, OnlyRegularFilesUnderTheCapAreRead) {
  auto dir = hostile::fresh_dir("image_kinds");
  std::filesystem::create_directories(dir + "/images");
  hostile::expect_error_quickly([&] { load_image(dir + "/images"); }, {dir + "/images", "directory"});
  hostile::expect_error_quickly([&] { load_image(dir + "/"); }, {"directory"});
  auto fifo = hostile::make_fifo(dir + "/fifo.png");
  hostile::expect_error_quickly([&] { load_image(fifo); }, {fifo, "FIFO"});
  std::filesystem::create_symlink("/dev/zero", dir + "/zero.png");
  hostile::expect_error_quickly([&] { load_image(dir + "/zero.png"); }, {"zero.png", "character device"});
  std::filesystem::create_symlink("/dev/urandom", dir + "/random.png");
  hostile::expect_error_quickly([&] { load_image(dir + "/random.png"); }, {"random.png", "character device"});
  // A sparse file one byte over the cap: nothing is read.
  const std::string big = dir + "/big.png";
  std::ofstream(big).close();
  std::filesystem::resize_file(big, kMaxImageFileBytes + 1);
  hostile::expect_error_quickly([&] { load_image(big); }, {big, "over the limit of 64 MiB"});
}

// Deterministic fuzzing: each mutation of a valid PNG must decode or throw erlvlm::Error.
TEST(Fuzz, MutatedPngsDecodeOrThrowError) {
  Image img(12, 9);
  for (size_t i = 0; i < img.pixels.size(); ++i) img.pixels[i] = static_cast<uint8_t>(i * 37);
  const std::vector<uint8_t> png = encode_png(img);
  const std::string valid(png.begin(), png.end());
  fuzz::Mutator mutate(2, std::string("\x00\xff\x7f\x80\x01IHDRIDAT", 13));
  int decoded = 0;
  for (int i = 0; i < 20000; ++i) {
    const std::string input = mutate(valid);
    try {
      Image out = decode_image(std::vector<uint8_t>(input.begin(), input.end()), "fuzz.png");
      EXPECT_EQ(out.pixels.size(), static_cast<size_t>(out.width) * out.height * 3);
      ++decoded;
    } catch (const Error&) {
    } catch (const std::exception& e) {
      FAIL() << "not an erlvlm::Error: " << e.what();
    }
  }
  EXPECT_GT(decoded, 0);
}

}  // namespace
}  // namespace erlvlm

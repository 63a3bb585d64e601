#include "erlvlm/core/image.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "erlvlm/core/error.h"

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

}  // namespace
}  // namespace erlvlm

#include "engine/io/png_io.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include "engine/io/atomic_file.h"

namespace fs = std::filesystem;

namespace {

TEST(PngIo, RoundTripsEveryPixelAndEqualPicturesGiveEqualFiles) {
  const fs::path d = fs::temp_directory_path() / ("mb_png_" + std::to_string(::getpid()));
  fs::create_directories(d);
  mb::RgbImage img;
  img.resize(37, 21);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) img.set(x, y, {std::uint8_t(7 * x), std::uint8_t(11 * y), std::uint8_t(x * y)});
  mb::writePng(d / "a.png", img);
  mb::writePng(d / "b.png", img);
  const mb::RgbImage back = mb::readPng(d / "a.png");
  EXPECT_EQ(back.width, 37);
  EXPECT_EQ(back.height, 21);
  EXPECT_TRUE(back.rgb == img.rgb);
  EXPECT_EQ(mb::readFile(d / "a.png"), mb::readFile(d / "b.png"));
  fs::remove_all(d);
}

TEST(PngIo, ErrorsNameTheFile) {
  mb::RgbImage empty;
  EXPECT_THROW(mb::writePng("/tmp/never.png", empty), mb::IoError);
  try {
    mb::readPng("/nonexistent/dir/x.png");
    FAIL();
  } catch (const mb::IoError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/dir/x.png"), std::string::npos);
  }
}

}  // namespace

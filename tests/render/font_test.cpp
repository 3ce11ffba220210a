#include "engine/render/font.h"

#include <gtest/gtest.h>

#include <set>

namespace {

std::vector<std::uint8_t> glyph(char c) {
  mb::RgbImage img;
  img.resize(6, 7);
  mb::drawText(img, 0, 0, std::string(1, c), {255, 255, 255});
  return img.rgb;
}

TEST(Font, EveryDigitAndLetterIsItsOwnShape) {
  std::set<std::vector<std::uint8_t>> seen;
  const std::string chars = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ.-_:/()^%";
  for (char c : chars) EXPECT_TRUE(seen.insert(glyph(c)).second) << "'" << c << "' looks like another glyph";
  EXPECT_EQ(glyph('a'), glyph('A'));  // lower case is drawn as upper case
  EXPECT_NE(glyph('~'), glyph(' '));  // unknown: a box, not nothing
}

TEST(Font, WidthAndClipping) {
  EXPECT_EQ(mb::textWidth("123", 2), 36);
  mb::RgbImage img;
  img.resize(10, 10);
  mb::drawText(img, -3, 8, "W8", {255, 0, 0}, 2);  // mostly outside: must not write out of bounds
  int lit = 0;
  for (int y = 0; y < 10; ++y)
    for (int x = 0; x < 10; ++x) lit += img.at(x, y).r == 255;
  EXPECT_GT(lit, 0);
}

}  // namespace

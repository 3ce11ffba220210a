#pragma once
/// \file
/// A tiny 5x7 bitmap font for labels on the contact sheet and the plots (frame numbers, axis ticks,
/// legends), so that pictures need no font library. Upper case only: lower-case letters are drawn as
/// upper case; characters it does not have are drawn as a small box.
#include <string_view>

#include "engine/render/image.h"

namespace mb {

inline constexpr int kGlyphWidth = 5, kGlyphHeight = 7;

/// Width in pixels of `text` at `scale` (each glyph 5 wide plus 1 of spacing, times scale).
int textWidth(std::string_view text, int scale = 1);

/// Draws `text` with its top-left corner at (x, y), each font pixel a scale x scale square; clipped to
/// the picture.
void drawText(RgbImage& image, int x, int y, std::string_view text, Rgb8 color, int scale = 1);

}  // namespace mb

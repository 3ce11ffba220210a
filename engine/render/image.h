#pragma once
/// \file
/// An 8-bit RGB picture: what the preview, the contact sheet and the plots draw into and what
/// engine/io/png_io.h writes. Plain data, rows top to bottom, three bytes per pixel.
#include <cstddef>
#include <cstdint>
#include <vector>

namespace mb {

struct Rgb8 {
  std::uint8_t r = 0, g = 0, b = 0;
  bool operator==(const Rgb8&) const = default;
};

struct RgbImage {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;  ///< width * height * 3 bytes, row-major from the top-left pixel

  /// Resizes and fills; keeps the allocation when the size does not change.
  void resize(int w, int h, Rgb8 fill = {}) {
    width = w;
    height = h;
    rgb.resize(std::size_t(w) * std::size_t(h) * 3);
    for (std::size_t i = 0; i < rgb.size(); i += 3) { rgb[i] = fill.r; rgb[i + 1] = fill.g; rgb[i + 2] = fill.b; }
  }
  std::size_t offset(int x, int y) const { return (std::size_t(y) * std::size_t(width) + std::size_t(x)) * 3; }
  Rgb8 at(int x, int y) const {
    const std::size_t o = offset(x, y);
    return {rgb[o], rgb[o + 1], rgb[o + 2]};
  }
  void set(int x, int y, Rgb8 c) {
    const std::size_t o = offset(x, y);
    rgb[o] = c.r; rgb[o + 1] = c.g; rgb[o + 2] = c.b;
  }
  /// Sets the pixel only when (x, y) is inside the picture: drawing code clips here.
  void plot(int x, int y, Rgb8 c) {
    if (x >= 0 && y >= 0 && x < width && y < height) set(x, y, c);
  }
};

}  // namespace mb

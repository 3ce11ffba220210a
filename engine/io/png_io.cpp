// libpng's simplified API (png_image): enough for 8-bit RGB in and out, and its headers stay here.
#include "engine/io/png_io.h"

#include <png.h>

#include <string>
#include <vector>

#include "engine/io/atomic_file.h"

namespace mb {

void writePng(const std::filesystem::path& path, const RgbImage& image) {
  if (image.width <= 0 || image.height <= 0 || image.rgb.size() != std::size_t(image.width) * image.height * 3)
    throw IoError(path, "empty or malformed picture (" + std::to_string(image.width) + "x" + std::to_string(image.height) + ")");
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  png.width = png_uint_32(image.width);
  png.height = png_uint_32(image.height);
  png.format = PNG_FORMAT_RGB;
  // Encode to memory first (size query, then the bytes), so the file itself is written atomically.
  png_alloc_size_t size = 0;
  if (!png_image_write_to_memory(&png, nullptr, &size, 0, image.rgb.data(), 0, nullptr))
    throw IoError(path, std::string("PNG encoding failed: ") + png.message);
  std::string bytes(size, '\0');
  if (!png_image_write_to_memory(&png, bytes.data(), &size, 0, image.rgb.data(), 0, nullptr))
    throw IoError(path, std::string("PNG encoding failed: ") + png.message);
  bytes.resize(size);
  writeFileAtomic(path, bytes);
}

RgbImage readPng(const std::filesystem::path& path) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&png, path.c_str())) throw IoError(path, std::string("not a readable PNG: ") + png.message);
  png.format = PNG_FORMAT_RGB;
  RgbImage out;
  out.width = int(png.width);
  out.height = int(png.height);
  out.rgb.resize(PNG_IMAGE_SIZE(png));
  if (!png_image_finish_read(&png, nullptr, out.rgb.data(), 0, nullptr)) {
    png_image_free(&png);
    throw IoError(path, std::string("PNG decoding failed: ") + png.message);
  }
  return out;
}

}  // namespace mb

#pragma once
/// \file
/// PNG files of RgbImage (8-bit RGB), through libpng, whose headers stay in png_io.cpp.
#include <filesystem>

#include "engine/io/io_error.h"
#include "engine/render/image.h"

namespace mb {

/// Writes the picture atomically (temporary + rename). The bytes depend only on the pixels, so equal
/// pictures give equal files. Throws IoError for an empty picture or a failed write.
void writePng(const std::filesystem::path& path, const RgbImage& image);

/// Reads any PNG libpng understands, converted to 8-bit RGB (alpha dropped). Throws IoError.
RgbImage readPng(const std::filesystem::path& path);

}  // namespace mb

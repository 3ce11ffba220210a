#pragma once
// The readers under test take a path (readObj, readCheckpoint: HDF5 opens files, not buffers), so each
// input is written to one temporary file per fuzzing process and read back from there. /dev/shm keeps
// that write in memory where it exists; it costs microseconds against the milliseconds of a read.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace mb::fuzz {

class InputFile {
 public:
  explicit InputFile(const std::string& extension) {
    std::error_code ec;
    const std::filesystem::path dir =
        std::filesystem::is_directory("/dev/shm", ec) ? std::filesystem::path("/dev/shm") : std::filesystem::temp_directory_path();
    path_ = dir / ("meltburn_fuzz_" + std::to_string(::getpid()) + extension);
  }
  ~InputFile() {
    std::error_code ec;
    std::filesystem::remove(path_, ec);
  }
  InputFile(const InputFile&) = delete;
  InputFile& operator=(const InputFile&) = delete;

  /// Replaces the file's contents with the input; aborts when it cannot (a broken harness, not a finding).
  const std::filesystem::path& write(const std::uint8_t* data, std::size_t size) {
    std::FILE* f = std::fopen(path_.c_str(), "wb");
    if (!f || (size > 0 && std::fwrite(data, 1, size, f) != size) || std::fclose(f) != 0) {
      std::perror(path_.c_str());
      std::abort();
    }
    return path_;
  }

 private:
  std::filesystem::path path_;
};

}  // namespace mb::fuzz

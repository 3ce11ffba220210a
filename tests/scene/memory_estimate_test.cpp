// `meltburn check` promises an estimate of peak memory: compare it with the peak resident memory of a
// real run of the same scene (a child process, so nothing else in this test inflates the figure).
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "engine/scene/scene_json.h"

namespace fs = std::filesystem;

// AddressSanitizer replaces the allocator: its shadow memory, red zones and a 256 MiB quarantine of freed
// blocks doubled the measured peak (346 MiB against 147 MiB estimated in build-asan), so what is measured
// there is ASan, not the engine.
#if defined(__SANITIZE_ADDRESS__)
#define MELTBURN_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define MELTBURN_ASAN 1
#endif
#endif

TEST(MemoryEstimate, WithinAThirdOfTheMeasuredPeak) {
#ifdef MELTBURN_ASAN
  GTEST_SKIP() << "the peak of an AddressSanitizer build measures ASan's allocator, not the engine's memory";
#endif
  mb::SceneDef s = mb::loadScene(std::string(MELTBURN_SOURCE_DIR) + "/scenes/smoke_plume.json");
  s.fluid.resolution = 64;  // 64 x 128 x 64 cells: large enough that the grids dominate the libraries
  const fs::path dir = fs::temp_directory_path() / ("meltburn_mem_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path scene = dir / "scene.json";
  std::ofstream(scene) << mb::sceneToJson(s);
  const std::string cmd = std::string(MELTBURN_CLI) + " run " + scene.string() + " --out " + (dir / "out").string() +
                          " --frames 2 --quiet";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  rusage ru{};
  getrusage(RUSAGE_CHILDREN, &ru);
  const double measured = double(ru.ru_maxrss) * 1024.0;
  const double estimate = double(mb::estimateMemory(s));
  std::printf("estimate %.1f MiB, measured peak %.1f MiB\n", estimate / 1048576.0, measured / 1048576.0);
  EXPECT_GT(estimate, measured / 1.33);
  EXPECT_LT(estimate, measured * 1.33);
  fs::remove_all(dir);
}

#include "engine/grid/mask.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cstdlib>
#include <random>
#include <vector>

namespace mb {
namespace {

// The definition: a cell is marked when a seed lies within radius along every axis.
std::vector<std::uint8_t> bruteForce(const std::vector<std::uint8_t>& seeds, int nx, int ny, int nz, int r) {
  std::vector<std::uint8_t> out(seeds.size(), 0);
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        if (!seeds[std::size_t(i) + std::size_t(nx) * (std::size_t(j) + std::size_t(ny) * std::size_t(k))]) continue;
        for (int c = std::max(0, k - r); c <= std::min(nz - 1, k + r); ++c)
          for (int b = std::max(0, j - r); b <= std::min(ny - 1, j + r); ++b)
            for (int a = std::max(0, i - r); a <= std::min(nx - 1, i + r); ++a)
              out[std::size_t(a) + std::size_t(nx) * (std::size_t(b) + std::size_t(ny) * std::size_t(c))] = 1;
      }
  return out;
}

TEST(Mask, BoxDilationIsTheUnionOfTheSeedsBoxes) {
  const int nx = 19, ny = 13, nz = 11;
  std::mt19937 rng(3);
  std::vector<std::uint8_t> seeds(std::size_t(nx) * ny * nz, 0);
  for (int t = 0; t < 25; ++t) seeds[std::uniform_int_distribution<std::size_t>(0, seeds.size() - 1)(rng)] = 7;
  seeds[0] = 1;                  // a corner
  seeds[seeds.size() - 1] = 1;   // the opposite corner
  std::vector<std::uint8_t> scratch;
  for (const int r : {0, 1, 2, 5, 30}) {
    std::vector<std::uint8_t> mask = seeds;
    dilateMaskBox(mask, scratch, nx, ny, nz, r);
    EXPECT_EQ(mask, bruteForce(seeds, nx, ny, nz, r)) << "radius " << r;
  }
}

TEST(Mask, BoxDilationIsTheSameAtOneAndTwoThreads) {
  const int nx = 64, ny = 48, nz = 40;
  std::mt19937 rng(9);
  std::vector<std::uint8_t> seeds(std::size_t(nx) * ny * nz, 0);
  for (int t = 0; t < 200; ++t) seeds[std::uniform_int_distribution<std::size_t>(0, seeds.size() - 1)(rng)] = 1;
  std::vector<std::uint8_t> a = seeds, b = seeds, scratch;
  {
    tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
    dilateMaskBox(a, scratch, nx, ny, nz, 3);
  }
  {
    tbb::global_control two(tbb::global_control::max_allowed_parallelism, 2);
    dilateMaskBox(b, scratch, nx, ny, nz, 3);
  }
  EXPECT_EQ(a, b);
  EXPECT_EQ(a, bruteForce(seeds, nx, ny, nz, 3));
}

}  // namespace
}  // namespace mb

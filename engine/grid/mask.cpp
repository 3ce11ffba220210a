#include "engine/grid/mask.h"

#include "engine/core/parallel.h"

#include <algorithm>
#include <cstddef>

namespace mb {

void dilateMaskBox(std::vector<std::uint8_t>& mask, std::vector<std::uint8_t>& scratch, int nx, int ny, int nz,
                   int radius) {
  const std::size_t sy = std::size_t(nx), sz = std::size_t(nx) * std::size_t(ny);
  const std::size_t rows = std::size_t(ny) * std::size_t(nz), n = sz * std::size_t(nz);
  if (scratch.size() != n) scratch.assign(n, 0);
  const int r = std::max(radius, 0);
  std::uint8_t* a = mask.data();
  std::uint8_t* b = scratch.data();
  // Which rows hold a mark after each pass: most rows of a band's or a sheet's mask are empty, and a row
  // of the next pass is empty unless one of the 2r + 1 rows it ORs is not (a test of flags, not of cells).
  std::vector<std::uint8_t> rowAny(rows), rowNext(rows);
  // x: a -> b, by the nearest marked cell on either side (two sweeps per row).
  parallelBlocks(rows, 64, [&](std::size_t r0, std::size_t r1) {
    for (std::size_t row = r0; row < r1; ++row) {
      const std::uint8_t* in = a + row * sy;
      std::uint8_t* out = b + row * sy;
      // A vectorized test first, the sweeps only if needed.
      std::uint8_t any = 0;
      for (int i = 0; i < nx; ++i) any |= in[i];
      rowAny[row] = any ? 1 : 0;
      if (!any) { std::fill(out, out + nx, std::uint8_t(0)); continue; }
      int last = -1 - r;
      for (int i = 0; i < nx; ++i) {
        if (in[i]) last = i;
        out[i] = std::uint8_t(i - last <= r);
      }
      last = nx + r;
      for (int i = nx - 1; i >= 0; --i) {
        if (in[i]) last = i;
        out[i] = std::uint8_t(out[i] | (last - i <= r));
      }
    }
  });
  // y: b -> a, and z: a -> b, as the OR of the rows within r along the axis.
  auto along = [&](const std::uint8_t* in, std::uint8_t* out, int count, std::size_t stride, bool alongY) {
    const std::ptrdiff_t rowStride = alongY ? 1 : std::ptrdiff_t(ny);  // rows between neighbours along the axis
    parallelBlocks(rows, 64, [&](std::size_t r0, std::size_t r1) {
      for (std::size_t row = r0; row < r1; ++row) {
        const int at = alongY ? int(row % std::size_t(ny)) : int(row / std::size_t(ny));
        std::uint8_t* o = out + row * sy;
        std::fill(o, o + nx, std::uint8_t(0));
        std::uint8_t any = 0;
        for (int d = std::max(0, at - r); d <= std::min(count - 1, at + r); ++d) {
          const std::size_t src = std::size_t(std::ptrdiff_t(row) + (std::ptrdiff_t(d) - at) * rowStride);
          if (!rowAny[src]) continue;
          any = 1;
          const std::uint8_t* in_row = in + row * sy + (std::ptrdiff_t(d) - at) * std::ptrdiff_t(stride);
          for (int i = 0; i < nx; ++i) o[i] |= in_row[i];
        }
        rowNext[row] = any;
      }
    });
    rowAny.swap(rowNext);
  };
  along(b, a, ny, sy, true);
  along(a, b, nz, sz, false);
  mask.swap(scratch);
}

}  // namespace mb

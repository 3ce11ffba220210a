// Checks of the continued cell-centre sample (sampleCentresContinued): a linear field is reproduced
// exactly up to the domain's boundary (the plain trilinear sample holds the outermost centres' value
// there), and between the centres it equals the plain trilinear sample bit for bit.
#include "engine/grid/interpolate.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

namespace mb {
namespace {

TEST(Interpolate, ContinuedCentreSampleIsExactForALinearFieldUpToTheBoundary) {
  Array3f a;
  a.resize(6, 5, 4);
  auto f = [](double x, double y, double z) { return 0.3 + 1.1 * x - 0.7 * y + 0.4 * z; };
  for (int k = 0; k < a.nz; ++k)
    for (int j = 0; j < a.ny; ++j)
      for (int i = 0; i < a.nx; ++i) a(i, j, k) = float(f(i + 0.5, j + 0.5, k + 0.5));
  const SampleLayout lay = SampleLayout::cells(a);
  double worstNearWall = 0, worstInside = 0, heldNearWall = 0;
  for (int s = 0; s <= 40; ++s) {
    // Points along a diagonal from one corner of the domain to the other, boundary included.
    const float x = float(a.nx * s / 40.0), y = float(a.ny * (40 - s) / 40.0), z = float(a.nz * s / 40.0);
    const double exact = f(x, y, z);
    const double continued = sampleCentresContinued(a, x, y, z), held = sampleIndex(a, lay, x, y, z);
    const bool inside = x >= 0.5f && x <= a.nx - 0.5f && y >= 0.5f && y <= a.ny - 0.5f && z >= 0.5f && z <= a.nz - 0.5f;
    if (inside) {
      worstInside = std::max(worstInside, std::abs(continued - exact));
      EXPECT_EQ(continued, held) << s;  // the same nested lerps between the centres
    } else {
      worstNearWall = std::max(worstNearWall, std::abs(continued - exact));
      heldNearWall = std::max(heldNearWall, std::abs(held - exact));
    }
  }
  EXPECT_LT(worstInside, 1e-5);
  EXPECT_LT(worstNearWall, 1e-5);
  EXPECT_GT(heldNearWall, 0.3);  // the held value misses the field by up to half a cell's slope
}

}  // namespace
}  // namespace mb

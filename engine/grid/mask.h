#pragma once
/// \file
/// Cell masks (one byte per cell, x fastest): the box dilation that the thin-shell visibility
/// (engine/fluid/advection.h cellsNearClosedFaces) and the MGPCG boundary band (engine/solve/mgpcg.cpp)
/// both need.
#include <cstdint>
#include <vector>

namespace mb {

/// mask becomes 1 at every cell within `radius` cells in box (Chebyshev) distance of a nonzero cell of
/// mask, 0 elsewhere. One axis at a time (the box is the product of three segments), parallel over rows;
/// `scratch` is a second mask of the same size (resized once, then reused). radius <= 0 only normalizes
/// the values to 0 / 1.
void dilateMaskBox(std::vector<std::uint8_t>& mask, std::vector<std::uint8_t>& scratch, int nx, int ny, int nz,
                   int radius);

}  // namespace mb

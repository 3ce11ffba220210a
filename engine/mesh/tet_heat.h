#pragma once
/// \file
/// Heat in a tetrahedral solid (issue 12: a solid warms from the fluid around it and by conduction
/// through its mesh): linear elements on the mesh's material positions, lumped mass, one backward-Euler
/// step of
///     dT/dt = alpha lap T + k_i (T_i^ext - T_i)
/// per call, i.e. (M + dt alpha K + dt M diag(k)) T' = M T + dt M diag(k) T^ext, solved by conjugate
/// gradients with a Jacobi preconditioner (the matrix is symmetric positive definite). K is the
/// cotangent stiffness, K_ab = sum_e V_e grad(phi_a) . grad(phi_b); its row sums vanish, so with k = 0 the
/// step conserves sum M T (the heat content) exactly, up to the solver's tolerance. Matrix-free: each
/// element keeps its 4x4 block; the product runs serially over the elements in order, so results are
/// the same at any thread count.
#include <array>
#include <cstddef>
#include <vector>

#include "engine/mesh/tet_mesh.h"

namespace mb {

struct TetHeat {
  std::vector<double> mass;                     ///< lumped: a quarter of each incident element's volume (m^3)
  std::vector<std::array<double, 10>> element;  ///< per element: K_e's upper triangle (00 01 02 03 11 12 13 22 23 33)
  std::vector<double> diagonal;                 ///< of K
  std::vector<double> r, z, p, q, x;            ///< CG buffers
};

/// Builds the lumped mass and the element blocks from the mesh's material positions.
void assembleTetHeat(const TetMesh& mesh, TetHeat& heat);

struct TetHeatStats {
  int iterations = 0;
  double residual = 0;  ///< relative, ||b - A T'|| / ||b||
};

/// One backward-Euler step of length dt on T (K per node), with diffusivity alpha (m^2/s), and per node
/// an exchange rate k (1/s; empty: none) toward the temperature `ambient` (K; read where k > 0).
/// Iterates to a relative residual of `tolerance`.
TetHeatStats stepTetHeat(const TetMesh& mesh, TetHeat& heat, double alpha, const std::vector<float>& k,
                         const std::vector<float>& ambient, double dt, std::vector<float>& T, double tolerance = 1e-8,
                         int maxIterations = 500);

}  // namespace mb

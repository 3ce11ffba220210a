#pragma once
/// \file
/// Sparse Cholesky through CHOLMOD (SuiteSparse 5.12). The CHOLMOD headers stay in the .cpp: hosts of
/// this header see only plain types. Two tools:
///  - CholmodSolver: a generic symmetric positive definite matrix given as triplets or CSC (FEM systems,
///    small Poisson problems), factored once, solved many times;
///  - CholmodPoissonSolver: assembles the pressure Poisson matrix of poisson.h and solves it directly
///    (the reference in tests, the direct method for small grids).
#include "engine/grid/array3.h"
#include "engine/solve/poisson.h"

#include <memory>
#include <vector>

namespace mb {

/// One matrix entry. Duplicates are summed.
struct SparseEntry {
  int row = 0, col = 0;
  double value = 0.0;
};

/// Sparse LL^T (or LDL^T, CHOLMOD's choice) of a symmetric positive definite n x n matrix.
class CholmodSolver {
 public:
  CholmodSolver();
  ~CholmodSolver();
  CholmodSolver(const CholmodSolver&) = delete;
  CholmodSolver& operator=(const CholmodSolver&) = delete;

  /// Analyses and factors the matrix; a matrix with the pattern of the last one factored (same n, same
  /// nonzero positions once duplicates are summed) skips the analysis and is only refactored
  /// numerically. Only the lower triangle (row >= col) is read, so either the full
  /// symmetric matrix or its lower half may be given. Returns false (and keeps no factor) if the matrix is
  /// not positive definite or CHOLMOD fails; throws std::invalid_argument for out-of-range indices.
  bool factor(int n, const std::vector<SparseEntry>& entries);

  /// The same from compressed sparse columns (colStart has n + 1 entries; row indices sorted or not).
  bool factorCsc(int n, const std::vector<int>& colStart, const std::vector<int>& rowIndex,
                 const std::vector<double>& values);

  /// x = A^{-1} b (b and x have size(); they may alias). Throws std::logic_error without a factor.
  void solve(const double* b, double* x) const;

  int size() const;
  bool isFactored() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Direct solve of the Poisson problem of a PoissonSystem. Enclosed components are made definite by
/// pinning their first cell (row and column removed); the right-hand side and the solution are projected
/// to mean zero on them, so the result equals the MGPCG one (the minimum-norm solution there).
class CholmodPoissonSolver {
 public:
  /// Builds and factors the matrix of s (copied; the solver keeps what it needs). Throws std::runtime_error
  /// if CHOLMOD fails.
  void setup(const PoissonSystem& s);
  /// Solves A x = b on the Fluid cells (b read there only; x resized, 0 off Fluid).
  void solve(const Array3d& b, Array3d& x);
  /// The assembled (reduced) matrix as triplets (lower triangle), for tests.
  const std::vector<SparseEntry>& matrix() const { return entries_; }

 private:
  PoissonSystem sys_;
  std::vector<std::size_t> cells_;  // unknown -> cell
  std::vector<SparseEntry> entries_;
  std::vector<double> rhs_, sol_;
  CholmodSolver chol_;
};

/// Assembles the reduced Poisson matrix of s: unknowns are the Fluid cells except one pinned cell per
/// enclosed component; cells receives unknown -> linear cell index. Lower triangle only.
void assemblePoissonMatrix(const PoissonSystem& s, std::vector<SparseEntry>& entries, std::vector<std::size_t>& cells);

}  // namespace mb

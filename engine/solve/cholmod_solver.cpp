#include "engine/solve/cholmod_solver.h"

#include <suitesparse/cholmod.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>

namespace mb {

constexpr std::size_t kSimplicialMax = 20000;

struct CholmodSolver::Impl {
  cholmod_common common;
  cholmod_factor* L = nullptr;
  // Solve workspaces, kept between calls (cholmod_solve2 reuses them).
  mutable cholmod_dense* B = nullptr;
  mutable cholmod_dense* X = nullptr;
  mutable cholmod_dense* Y = nullptr;
  mutable cholmod_dense* E = nullptr;
  int n = 0;
  // The pattern L was analysed for (CSC column starts and row indices of the lower triangle): a matrix
  // with the same pattern (an FEM system every Newton iteration, a Poisson matrix with new weights)
  // is refactored numerically only, skipping the fill-reducing ordering and symbolic analysis.
  std::vector<int> patternP, patternI;

  Impl() {
    cholmod_start(&common);
    common.print = 0;
    common.error_handler = nullptr;
  }
  ~Impl() {
    release();
    cholmod_finish(&common);
  }
  void release() {
    if (L) cholmod_free_factor(&L, &common);
    if (B) cholmod_free_dense(&B, &common);
    if (X) cholmod_free_dense(&X, &common);
    if (Y) cholmod_free_dense(&Y, &common);
    if (E) cholmod_free_dense(&E, &common);
    n = 0;
    patternP.clear();
    patternI.clear();
  }
  bool samePattern(const cholmod_sparse* A) const {
    if (!L || int(A->nrow) != n) return false;
    const int* Ap = static_cast<const int*>(A->p);
    const int* Ai = static_cast<const int*>(A->i);
    const std::size_t nnz = std::size_t(Ap[A->ncol]);
    return patternP.size() == A->ncol + 1 && patternI.size() == nnz && std::equal(Ap, Ap + A->ncol + 1, patternP.begin()) &&
           std::equal(Ai, Ai + nnz, patternI.begin());
  }
  bool factorSparse(cholmod_sparse* A) {
    if (!samePattern(A)) {
      release();
      // Small systems (a multigrid coarsest level, solved once per V-cycle): a simplicial factor needs
      // no BLAS, whose supernodal calls (and OpenBLAS's own threads) cost more than the arithmetic here.
      common.supernodal = A->nrow <= kSimplicialMax ? CHOLMOD_SIMPLICIAL : CHOLMOD_AUTO;
      L = cholmod_analyze(A, &common);
      if (!L || common.status < CHOLMOD_OK) { if (L) cholmod_free_factor(&L, &common); return false; }
      const int* Ap = static_cast<const int*>(A->p);
      const int* Ai = static_cast<const int*>(A->i);
      patternP.assign(Ap, Ap + A->ncol + 1);
      patternI.assign(Ai, Ai + Ap[A->ncol]);
    }
    const int ok = cholmod_factorize(A, L, &common);
    if (!ok || common.status != CHOLMOD_OK || L->minor < L->n) { release(); return false; }
    // A simplicial LDL' of an indefinite matrix can succeed with negative pivots: require D > 0.
    if (!L->is_super && !L->is_ll) {
      const int* Lp = static_cast<const int*>(L->p);
      const double* Lx = static_cast<const double*>(L->x);
      for (std::size_t j = 0; j < L->n; ++j)
        if (!(Lx[Lp[j]] > 0.0)) { release(); return false; }
    }
    n = int(A->nrow);
    if (!B) B = cholmod_allocate_dense(std::size_t(n), 1, std::size_t(n), CHOLMOD_REAL, &common);
    return B != nullptr;
  }
};

CholmodSolver::CholmodSolver() : impl_(std::make_unique<Impl>()) {}
CholmodSolver::~CholmodSolver() = default;
int CholmodSolver::size() const { return impl_->n; }
bool CholmodSolver::isFactored() const { return impl_->L != nullptr; }

bool CholmodSolver::factor(int n, const std::vector<SparseEntry>& entries) {
  Impl& m = *impl_;
  if (n <= 0) throw std::invalid_argument("CholmodSolver::factor: n must be positive");
  std::size_t lower = 0;
  for (const SparseEntry& e : entries) {
    if (e.row < 0 || e.row >= n || e.col < 0 || e.col >= n)
      throw std::invalid_argument("CholmodSolver::factor: entry index out of range");
    if (e.row >= e.col) ++lower;
  }
  // stype = -1: symmetric, lower triangle stored.
  cholmod_triplet* T = cholmod_allocate_triplet(std::size_t(n), std::size_t(n), std::max<std::size_t>(lower, 1), -1,
                                                CHOLMOD_REAL, &m.common);
  if (!T) { m.release(); return false; }
  int* ti = static_cast<int*>(T->i);
  int* tj = static_cast<int*>(T->j);
  double* tx = static_cast<double*>(T->x);
  std::size_t k = 0;
  for (const SparseEntry& e : entries)
    if (e.row >= e.col) { ti[k] = e.row; tj[k] = e.col; tx[k] = e.value; ++k; }
  T->nnz = k;
  cholmod_sparse* A = cholmod_triplet_to_sparse(T, k, &m.common);
  cholmod_free_triplet(&T, &m.common);
  if (!A) { m.release(); return false; }
  const bool ok = m.factorSparse(A);
  cholmod_free_sparse(&A, &m.common);
  return ok;
}

bool CholmodSolver::factorCsc(int n, const std::vector<int>& colStart, const std::vector<int>& rowIndex,
                              const std::vector<double>& values) {
  if (n <= 0 || colStart.size() != std::size_t(n) + 1 || rowIndex.size() != values.size() ||
      std::size_t(colStart.back()) != values.size())
    throw std::invalid_argument("CholmodSolver::factorCsc: inconsistent CSC arrays");
  std::vector<SparseEntry> entries;
  entries.reserve(values.size());
  for (int c = 0; c < n; ++c)
    for (int p = colStart[std::size_t(c)]; p < colStart[std::size_t(c) + 1]; ++p)
      entries.push_back(SparseEntry{rowIndex[std::size_t(p)], c, values[std::size_t(p)]});
  return factor(n, entries);
}

void CholmodSolver::solve(const double* b, double* x) const {
  Impl& m = *impl_;
  if (!m.L) throw std::logic_error("CholmodSolver::solve without a factor");
  std::memcpy(m.B->x, b, sizeof(double) * std::size_t(m.n));
  if (!cholmod_solve2(CHOLMOD_A, m.L, m.B, nullptr, &m.X, nullptr, &m.Y, &m.E, &m.common))
    throw std::runtime_error("CholmodSolver::solve: cholmod_solve2 failed");
  std::memcpy(x, m.X->x, sizeof(double) * std::size_t(m.n));
}

void assemblePoissonMatrix(const PoissonSystem& s, std::vector<SparseEntry>& entries, std::vector<std::size_t>& cells) {
  std::vector<std::uint8_t> pinned(s.cellCount(), 0);
  for (int c = 0; c < s.enclosedComponentCount(); ++c) pinned[s.enclosedRuns[s.enclosedOffsets[std::size_t(c)]].begin] = 1;
  std::vector<int> unknown(s.cellCount(), -1);
  cells.clear();
  for (std::size_t c = 0; c < s.cellCount(); ++c)
    if (s.isFluid(c) && !pinned[c]) { unknown[c] = int(cells.size()); cells.push_back(c); }
  entries.clear();
  entries.reserve(cells.size() * 4);
  const std::size_t sy = std::size_t(s.nx), sz = std::size_t(s.nx) * s.ny;
  for (std::size_t u = 0; u < cells.size(); ++u) {
    const std::size_t c = cells[u];
    const int i = int(c % sy), j = int((c / sy) % std::size_t(s.ny)), k = int(c / sz);
    entries.push_back(SparseEntry{int(u), int(u), double(s.diag.data[c])});
    // Lower triangle: neighbours with a larger unknown index (they come later in linear order). The
    // off-diagonal is -w_f with face weights (a closed face, w_f = 0, adds nothing), else -1.
    float wxp = 1.0f, wyp = 1.0f, wzp = 1.0f;
    if (s.weighted) {
      const FaceRowWeights W = faceRowWeights(s, c / sy);
      wxp = W.x[i + 1]; wyp = W.yhi[i]; wzp = W.zhi[i];
    }
    auto nb = [&](bool inside, std::size_t m, float wf) {
      if (inside && unknown[m] > int(u) && wf > 0.0f) entries.push_back(SparseEntry{unknown[m], int(u), -double(wf)});
    };
    nb(i < s.nx - 1, c + 1, wxp);
    nb(j < s.ny - 1, c + sy, wyp);
    nb(k < s.nz - 1, c + sz, wzp);
  }
}

void CholmodPoissonSolver::setup(const PoissonSystem& s) {
  sys_ = s;
  assemblePoissonMatrix(sys_, entries_, cells_);
  rhs_.assign(cells_.size(), 0.0);
  sol_.assign(cells_.size(), 0.0);
  if (!cells_.empty() && !chol_.factor(int(cells_.size()), entries_))
    throw std::runtime_error("CholmodPoissonSolver: factorization failed");
}

void CholmodPoissonSolver::solve(const Array3d& b, Array3d& x) {
  if (b.nx != sys_.nx || b.ny != sys_.ny || b.nz != sys_.nz)
    throw std::invalid_argument("CholmodPoissonSolver::solve: b has the wrong shape");
  Array3d bp = b;  // direct method for small grids: a copy is fine here
  for (std::size_t c = 0; c < bp.size(); ++c) if (!sys_.isFluid(c)) bp.data[c] = 0.0;
  removeEnclosedMeans(sys_, bp.ptr());
  x.resize(sys_.nx, sys_.ny, sys_.nz, 0.0);
  if (cells_.empty()) return;
  for (std::size_t u = 0; u < cells_.size(); ++u) rhs_[u] = bp.data[cells_[u]];
  chol_.solve(rhs_.data(), sol_.data());
  for (std::size_t u = 0; u < cells_.size(); ++u) x.data[cells_[u]] = sol_[u];
  removeEnclosedMeans(sys_, x.ptr());
}

}  // namespace mb

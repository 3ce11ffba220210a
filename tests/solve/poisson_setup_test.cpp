// The setup for a new cell-kind pattern (engine/solve/poisson.h buildPoissonSystem, engine/solve/mgpcg.h
// MgpcgSolver::setup), which a liquid redoes every substep: the run-based component labelling against an
// independent flood fill, a rebuilt system against a fresh one, and a reused solver against a fresh solver
// over a sequence of dam-break patterns (bit for bit), with the coarsest factor kept when it can be.
#include "engine/solve/mgpcg.h"
#include "engine/solve/poisson.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace mb {
namespace {

constexpr std::uint8_t kF = std::uint8_t(CellKind::Fluid);
constexpr std::uint8_t kS = std::uint8_t(CellKind::Solid);
constexpr std::uint8_t kA = std::uint8_t(CellKind::Air);

/// Random kinds: Fluid with probability pf, Solid ps, else Air. Many small components, many enclosed.
Array3u8 randomKinds(int nx, int ny, int nz, double pf, double ps, unsigned seed) {
  Array3u8 k;
  k.resize(nx, ny, nz, kF);
  std::mt19937 gen(seed);
  std::uniform_real_distribution<double> d(0.0, 1.0);
  for (auto& v : k.data) {
    const double r = d(gen);
    v = r < pf ? kF : (r < pf + ps ? kS : kA);
  }
  return k;
}

/// The reference: a breadth-first flood fill from cells in linear order, and the diagonal counted directly.
struct Reference {
  std::vector<std::int32_t> label;
  std::vector<std::uint8_t> open;  // per component
  std::vector<float> diag;
  std::size_t fluid = 0;
};

Reference referenceSystem(const Array3u8& kind, const DomainBoundary& bc, float ghostWeight) {
  const int nx = kind.nx, ny = kind.ny, nz = kind.nz;
  Reference ref;
  ref.label.assign(kind.size(), -1);
  ref.diag.assign(kind.size(), 0.0f);
  const int di[6] = {-1, 1, 0, 0, 0, 0}, dj[6] = {0, 0, -1, 1, 0, 0}, dk[6] = {0, 0, 0, 0, -1, 1};
  auto inside = [&](int i, int j, int k) { return i >= 0 && i < nx && j >= 0 && j < ny && k >= 0 && k < nz; };
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        if (kind(i, j, k) != kF) continue;
        ++ref.fluid;
        float d = 0.0f;
        for (int f = 0; f < 6; ++f) {
          const int a = i + di[f], b = j + dj[f], c = k + dk[f];
          if (inside(a, b, c)) { if (kind(a, b, c) != kS) d += 1.0f; }
          else if (bc[std::size_t(f)] == BoundaryKind::Open) d += ghostWeight;
        }
        ref.diag[kind.index(i, j, k)] = d;
      }
  std::vector<std::size_t> queue;
  for (std::size_t c0 = 0; c0 < kind.size(); ++c0) {
    if (kind.data[c0] != kF || ref.label[c0] >= 0) continue;
    const std::int32_t id = std::int32_t(ref.open.size());
    bool open = false;
    ref.label[c0] = id;
    queue.assign(1, c0);
    for (std::size_t q = 0; q < queue.size(); ++q) {
      const std::size_t c = queue[q];
      const int i = int(c % std::size_t(nx)), j = int((c / std::size_t(nx)) % std::size_t(ny)), k = int(c / (std::size_t(nx) * ny));
      for (int f = 0; f < 6; ++f) {
        const int a = i + di[f], b = j + dj[f], cc = k + dk[f];
        if (!inside(a, b, cc)) { open |= bc[std::size_t(f)] == BoundaryKind::Open; continue; }
        const std::size_t n = kind.index(a, b, cc);
        if (kind.data[n] == kA) open = true;
        if (kind.data[n] == kF && ref.label[n] < 0) { ref.label[n] = id; queue.push_back(n); }
      }
    }
    ref.open.push_back(open ? 1 : 0);
  }
  return ref;
}

void expectMatchesReference(const PoissonSystem& s, const Array3u8& kind, const DomainBoundary& bc, float ghostWeight) {
  const Reference ref = referenceSystem(kind, bc, ghostWeight);
  EXPECT_EQ(s.fluidCount, ref.fluid);
  ASSERT_EQ(s.component.size(), ref.label.size());
  EXPECT_TRUE(s.component == ref.label) << "component ids differ from a flood fill in linear order";
  for (std::size_t c = 0; c < kind.size(); ++c) {
    ASSERT_EQ(s.diag.data[c], ref.diag[c]) << "cell " << c;  // small integers (or + the ghost weight): exact
    ASSERT_EQ(s.invDiag.data[c], ref.diag[c] > 0.0f ? 1.0f / ref.diag[c] : 0.0f) << "cell " << c;
  }
  // Enclosed components: in component order, each a list of maximal x-runs in linear order covering it.
  std::vector<std::int32_t> enclosedIds;
  for (std::size_t c = 0; c < ref.open.size(); ++c) if (!ref.open[c]) enclosedIds.push_back(std::int32_t(c));
  ASSERT_EQ(s.enclosedComponentCount(), int(enclosedIds.size()));
  for (std::size_t e = 0; e < enclosedIds.size(); ++e) {
    std::vector<CellRun> expect;
    std::size_t cells = 0;
    for (std::size_t c = 0; c < kind.size(); ++c) {
      if (ref.label[c] != enclosedIds[e]) continue;
      ++cells;
      const bool extends = !expect.empty() && expect.back().begin + expect.back().length == c && c % std::size_t(kind.nx) != 0;
      if (extends) ++expect.back().length;
      else expect.push_back(CellRun{c, 1});
    }
    EXPECT_EQ(s.enclosedCellCounts[e], cells);
    const std::size_t b = s.enclosedOffsets[e], n = s.enclosedOffsets[e + 1] - b;
    ASSERT_EQ(n, expect.size()) << "enclosed component " << e;
    for (std::size_t r = 0; r < n; ++r) {
      EXPECT_EQ(s.enclosedRuns[b + r].begin, expect[r].begin);
      EXPECT_EQ(s.enclosedRuns[b + r].length, expect[r].length);
    }
  }
}

TEST(PoissonSetup, ComponentsAndDiagonalMatchAFloodFill) {
  // Sparse Fluid (many tiny enclosed pieces), dense Fluid (one big piece with Solid holes), odd sizes,
  // Open and Wall sides, a coarse-level ghost weight; at 1 and 2 threads.
  struct Case { int nx, ny, nz; double pf, ps; unsigned seed; bool openTop; float gw; };
  const Case cases[] = {{17, 13, 11, 0.35, 0.45, 1, false, 1.0f}, {17, 13, 11, 0.35, 0.45, 2, true, 1.0f},
                        {24, 20, 9, 0.7, 0.25, 3, false, 1.0f},   {24, 20, 9, 0.7, 0.25, 4, true, 1.3333334f},
                        {1, 7, 5, 0.6, 0.3, 5, false, 1.0f},       {31, 1, 3, 0.8, 0.15, 6, true, 1.0f}};
  for (const int threads : {1, 2}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
    for (const Case& c : cases) {
      const Array3u8 kind = randomKinds(c.nx, c.ny, c.nz, c.pf, c.ps, c.seed);
      DomainBoundary bc;
      bc.fill(BoundaryKind::Wall);
      if (c.openTop) bc[int(Side::YMax)] = BoundaryKind::Open;
      PoissonSystem s;
      buildPoissonSystem(kind, bc, s, c.gw);
      SCOPED_TRACE(testing::Message() << c.nx << "x" << c.ny << "x" << c.nz << " seed " << c.seed << " threads " << threads);
      expectMatchesReference(s, kind, bc, c.gw);
      if (c.seed == 1) { EXPECT_GT(s.enclosedComponentCount(), 10); }  // the case exercises many enclosed pieces
    }
  }
}

TEST(PoissonSetup, RebuiltSystemEqualsAFreshOne) {
  // One PoissonSystem rebuilt for a sequence of patterns (same shape, then a new shape, then back) must hold
  // exactly what a fresh build holds: no leftovers from the previous pattern in the reused buffers.
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  bc[int(Side::XMax)] = BoundaryKind::Open;
  PoissonSystem reused;
  const int shapes[][3] = {{20, 18, 16}, {20, 18, 16}, {9, 12, 7}, {20, 18, 16}};
  for (int step = 0; step < 4; ++step) {
    const Array3u8 kind = randomKinds(shapes[step][0], shapes[step][1], shapes[step][2], 0.5 + 0.1 * step, 0.3, 10u + unsigned(step));
    buildPoissonSystem(kind, bc, reused);
    PoissonSystem fresh;
    buildPoissonSystem(kind, bc, fresh);
    SCOPED_TRACE(step);
    EXPECT_EQ(reused.fluidCount, fresh.fluidCount);
    EXPECT_TRUE(reused.kind.data == fresh.kind.data);
    EXPECT_EQ(std::memcmp(reused.diag.ptr(), fresh.diag.ptr(), fresh.diag.size() * sizeof(float)), 0);
    EXPECT_EQ(std::memcmp(reused.invDiag.ptr(), fresh.invDiag.ptr(), fresh.invDiag.size() * sizeof(float)), 0);
    EXPECT_TRUE(reused.component == fresh.component);
    EXPECT_TRUE(reused.enclosedOffsets == fresh.enclosedOffsets);
    EXPECT_TRUE(reused.enclosedCellCounts == fresh.enclosedCellCounts);
    ASSERT_EQ(reused.enclosedRuns.size(), fresh.enclosedRuns.size());
    for (std::size_t r = 0; r < fresh.enclosedRuns.size(); ++r) {
      EXPECT_EQ(reused.enclosedRuns[r].begin, fresh.enclosedRuns[r].begin);
      EXPECT_EQ(reused.enclosedRuns[r].length, fresh.enclosedRuns[r].length);
    }
    expectMatchesReference(reused, kind, bc, 1.0f);
  }
}

/// A liquid block of height h (fraction of the tank) in the x-, z- corner, and in `sealed` steps a Solid
/// shell around a pocket of liquid (an enclosed component).
void damBreakPattern(int n, double h, bool sealed, Array3f& phi, Array3u8& kind) {
  phi.resize(n, n, n);
  kind.resize(n, n, n);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double x = (i + 0.5) / n, y = (j + 0.5) / n, z = (k + 0.5) / n;
        const double dx = x - 0.43, dy = y - h, dz = z - 0.39;
        const double out = std::sqrt(std::max(dx, 0.0) * std::max(dx, 0.0) + std::max(dy, 0.0) * std::max(dy, 0.0) +
                                     std::max(dz, 0.0) * std::max(dz, 0.0));
        double d = out + std::min(std::max({dx, dy, dz}), 0.0);
        const double box = std::max({std::abs(x - 0.75), std::abs(y - 0.25), std::abs(z - 0.75)});
        const bool shell = sealed && box < 0.16 && box >= 0.1;
        if (sealed && box < 0.1) d = -0.05;
        phi(i, j, k) = float(d);
        kind(i, j, k) = shell ? kS : (d < 0.0 ? kF : kA);
      }
}

TEST(PoissonSetup, ReusedSolverMatchesAFreshSolverOverADamBreak) {
  // The liquid's use: one solver set up again at every step for a new pattern. Each step's solution must be
  // bit-identical to that of a solver that never saw another pattern, at 1 and 2 threads; the coarsest
  // factor is kept whenever the coarsest pattern repeats (here: heights within one coarse cell).
  const int n = 32;
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  const double heights[] = {0.61, 0.60, 0.58, 0.58, 0.52, 0.47, 0.46, 0.40};
  std::vector<std::vector<double>> byThreads;
  for (const int threads : {1, 2}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
    MgpcgSolver reused;
    std::vector<double> all;
    int setups = 0;
    for (int step = 0; step < 8; ++step) {
      Array3f phi;
      Array3u8 kind;
      damBreakPattern(n, heights[step], step == 5, phi, kind);
      reused.setup(kind, bc, {}, &phi);
      ++setups;
      MgpcgSolver fresh;
      fresh.setup(kind, bc, {}, &phi);
      Array3d b;
      b.resize(n, n, n, 0.0);
      std::mt19937 gen(100u + unsigned(step));
      std::uniform_real_distribution<double> d(-1.0, 1.0);
      for (std::size_t c = 0; c < b.size(); ++c) b.data[c] = kind.data[c] == kF ? d(gen) : 0.0;
      Array3d xr, xf;
      const MgpcgStats sr = reused.solve(b, xr), sf = fresh.solve(b, xf);
      SCOPED_TRACE(testing::Message() << "step " << step << " threads " << threads);
      EXPECT_TRUE(sr.converged);
      EXPECT_LT(sr.relativeResidual, 1e-6);
      EXPECT_EQ(sr.iterations, sf.iterations);
      EXPECT_EQ(sr.relativeResidual, sf.relativeResidual);
      ASSERT_EQ(xr.size(), xf.size());
      EXPECT_EQ(std::memcmp(xr.ptr(), xf.ptr(), xf.size() * sizeof(double)), 0) << "reused solver differs from a fresh one";
      if (step == 5) { EXPECT_EQ(reused.system().enclosedComponentCount(), 1); }
      all.insert(all.end(), xr.data.begin(), xr.data.end());
    }
    // Steps 2 -> 3 repeat the pattern exactly: the factor must be kept at least there.
    EXPECT_LT(reused.coarseFactorizations(), setups);
    EXPECT_GE(reused.coarseFactorizations(), 2);  // the sealed pocket changes the coarsest pattern
    byThreads.push_back(std::move(all));
  }
  EXPECT_TRUE(byThreads[0] == byThreads[1]) << "1 and 2 threads differ";
}

TEST(PoissonSetup, SamePatternKeepsTheCoarseFactorAndNewOneRefactors) {
  const int n = 32;
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  Array3f phiA, phiB;
  Array3u8 kindA, kindB;
  damBreakPattern(n, 0.6, false, phiA, kindA);
  damBreakPattern(n, 0.3, false, phiB, kindB);  // half the height: the coarsest (8^3) pattern changes
  MgpcgSolver mg;
  mg.setup(kindA, bc, {}, &phiA);
  EXPECT_EQ(mg.coarseFactorizations(), 1);
  mg.setup(kindA, bc, {}, &phiA);
  EXPECT_EQ(mg.coarseFactorizations(), 1);
  mg.setup(kindB, bc, {}, &phiB);
  EXPECT_EQ(mg.coarseFactorizations(), 2);
  DomainBoundary openTop = bc;
  openTop[int(Side::YMax)] = BoundaryKind::Open;  // same kinds, other sides: a different coarse matrix
  mg.setup(kindB, openTop, {}, &phiB);
  EXPECT_EQ(mg.coarseFactorizations(), 3);
}

// ---- Per-face weights (FaceWeights): the variable-coefficient operator and closed faces. ----

/// Face weights of an (nx,ny,nz) grid, uniform in [lo, hi), a fraction pZero of them exactly 0.
FaceWeights randomWeights(int nx, int ny, int nz, float lo, float hi, double pZero, unsigned seed) {
  FaceWeights w;
  w.x.resize(nx + 1, ny, nz);
  w.y.resize(nx, ny + 1, nz);
  w.z.resize(nx, ny, nz + 1);
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (Array3f* a : {&w.x, &w.y, &w.z})
    for (float& v : a->data) v = u(gen) < pZero ? 0.0f : d(gen);
  return w;
}

FaceWeights unitWeights(int nx, int ny, int nz) { return randomWeights(nx, ny, nz, 1.0f, 1.0f, 0.0, 1); }

/// The weight of the face between cell (i,j,k) and its neighbour in direction f (order -x,+x,-y,+y,-z,+z).
float faceWeight(const FaceWeights& w, int i, int j, int k, int f) {
  switch (f) {
    case 0: return w.x(i, j, k);
    case 1: return w.x(i + 1, j, k);
    case 2: return w.y(i, j, k);
    case 3: return w.y(i, j + 1, k);
    case 4: return w.z(i, j, k);
    default: return w.z(i, j, k + 1);
  }
}

/// The weighted reference: diagonal summed face by face, components by a flood fill through faces of positive
/// weight (open if such a face reaches Air or an Open side).
Reference referenceWeighted(const Array3u8& kind, const DomainBoundary& bc, const FaceWeights& w) {
  const int nx = kind.nx, ny = kind.ny, nz = kind.nz;
  Reference ref;
  ref.label.assign(kind.size(), -1);
  ref.diag.assign(kind.size(), 0.0f);
  const int di[6] = {-1, 1, 0, 0, 0, 0}, dj[6] = {0, 0, -1, 1, 0, 0}, dk[6] = {0, 0, 0, 0, -1, 1};
  auto inside = [&](int i, int j, int k) { return i >= 0 && i < nx && j >= 0 && j < ny && k >= 0 && k < nz; };
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        if (kind(i, j, k) != kF) continue;
        ++ref.fluid;
        float d = 0.0f;
        for (int f = 0; f < 6; ++f) {
          const float wf = faceWeight(w, i, j, k, f);
          if (wf == 0.0f) continue;
          const int a = i + di[f], b = j + dj[f], c = k + dk[f];
          if (inside(a, b, c)) { if (kind(a, b, c) != kS) d += wf; }
          else if (bc[std::size_t(f)] == BoundaryKind::Open) d += wf;
        }
        ref.diag[kind.index(i, j, k)] = d;
      }
  std::vector<std::size_t> queue;
  for (std::size_t c0 = 0; c0 < kind.size(); ++c0) {
    if (kind.data[c0] != kF || ref.label[c0] >= 0) continue;
    const std::int32_t id = std::int32_t(ref.open.size());
    bool open = false;
    ref.label[c0] = id;
    queue.assign(1, c0);
    for (std::size_t q = 0; q < queue.size(); ++q) {
      const std::size_t c = queue[q];
      const int i = int(c % std::size_t(nx)), j = int((c / std::size_t(nx)) % std::size_t(ny)), k = int(c / (std::size_t(nx) * ny));
      for (int f = 0; f < 6; ++f) {
        if (faceWeight(w, i, j, k, f) == 0.0f) continue;
        const int a = i + di[f], b = j + dj[f], cc = k + dk[f];
        if (!inside(a, b, cc)) { open |= bc[std::size_t(f)] == BoundaryKind::Open; continue; }
        const std::size_t n = kind.index(a, b, cc);
        if (kind.data[n] == kA) open = true;
        if (kind.data[n] == kF && ref.label[n] < 0) { ref.label[n] = id; queue.push_back(n); }
      }
    }
    ref.open.push_back(open ? 1 : 0);
  }
  return ref;
}

TEST(PoissonWeights, DiagonalAndComponentsMatchAWeightedFloodFill) {
  // Random kinds and weights with many closed faces (runs split inside a row, rows joined only through open
  // faces), odd sizes, Open and Wall sides, 1 and 2 threads.
  struct Case { int nx, ny, nz; double pf, ps, pZero; unsigned seed; };
  const Case cases[] = {{17, 13, 11, 0.8, 0.1, 0.3, 1}, {24, 20, 9, 0.9, 0.05, 0.05, 2}, {9, 8, 7, 0.7, 0.15, 0.5, 3},
                        {1, 7, 5, 0.8, 0.1, 0.2, 4}};
  for (const int threads : {1, 2}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
    for (const Case& c : cases) {
      const Array3u8 kind = randomKinds(c.nx, c.ny, c.nz, c.pf, c.ps, c.seed);
      const FaceWeights w = randomWeights(c.nx, c.ny, c.nz, 0.25f, 4.0f, c.pZero, 50 + c.seed);
      DomainBoundary bc;
      bc.fill(BoundaryKind::Wall);
      bc[int(Side::XMin)] = BoundaryKind::Open;
      bc[int(Side::YMax)] = BoundaryKind::Open;
      PoissonSystem s;
      buildPoissonSystem(kind, bc, s, 1.0f, &w);
      SCOPED_TRACE(testing::Message() << c.nx << "x" << c.ny << "x" << c.nz << " seed " << c.seed << " threads " << threads);
      ASSERT_TRUE(s.weighted);
      const Reference ref = referenceWeighted(kind, bc, w);
      EXPECT_EQ(s.fluidCount, ref.fluid);
      EXPECT_TRUE(s.component == ref.label) << "component ids differ from a weighted flood fill";
      int enclosed = 0;
      for (const std::uint8_t o : ref.open) enclosed += o ? 0 : 1;
      EXPECT_EQ(s.enclosedComponentCount(), enclosed);
      std::size_t enclosedCells = 0;
      for (std::size_t cell = 0; cell < kind.size(); ++cell) {
        // The same weights added in the same order (-x, +x, -y, +y, -z, +z): exact.
        ASSERT_EQ(s.diag.data[cell], ref.diag[cell]) << "cell " << cell;
        if (ref.label[cell] >= 0 && !ref.open[std::size_t(ref.label[cell])]) ++enclosedCells;
      }
      std::size_t counted = 0;
      for (const std::size_t n : s.enclosedCellCounts) counted += n;
      EXPECT_EQ(counted, enclosedCells);
      if (c.seed == 3) { EXPECT_GT(enclosed, 5); }  // many pieces cut off by closed faces alone
    }
  }
}

TEST(PoissonWeights, OperatorIsSymmetricAndPositiveDefiniteOnItsRange) {
  // Mixed weights (a 1:1000 range and closed faces), Air, Solid, an Open side: the dense matrix of A over
  // the Fluid cells is exactly symmetric, A_cn = -w_f, and its eigenvalues are positive except one zero per
  // enclosed component (the constants there).
  const int nx = 9, ny = 8, nz = 7;
  const Array3u8 kind = randomKinds(nx, ny, nz, 0.75, 0.12, 21);
  FaceWeights w = randomWeights(nx, ny, nz, 0.5f, 2.0f, 0.1, 22);
  for (float& v : w.y.data) if (v > 1.5f) v *= 1e-3f;  // a density jump of 1000 on some faces
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  bc[int(Side::ZMax)] = BoundaryKind::Open;
  PoissonSystem s;
  buildPoissonSystem(kind, bc, s, 1.0f, &w);
  std::vector<std::size_t> cells;
  for (std::size_t c = 0; c < kind.size(); ++c) if (s.isFluid(c)) cells.push_back(c);
  const std::size_t n = cells.size();
  std::vector<double> A(n * n, 0.0);
  Array3d e, y;
  e.resize(nx, ny, nz, 0.0);
  y.resize(nx, ny, nz, 0.0);
  for (std::size_t col = 0; col < n; ++col) {
    e.data[cells[col]] = 1.0;
    applyPoisson(s, e.ptr(), y.ptr());
    e.data[cells[col]] = 0.0;
    for (std::size_t row = 0; row < n; ++row) A[row * n + col] = y.data[cells[row]];
  }
  double maxOff = 0.0;
  for (std::size_t a = 0; a < n; ++a)
    for (std::size_t b = 0; b < n; ++b) {
      ASSERT_EQ(A[a * n + b], A[b * n + a]) << a << "," << b;
      if (a != b) maxOff = std::max(maxOff, std::fabs(A[a * n + b]));
    }
  EXPECT_GT(maxOff, 0.0);
  // A_cn = -w_f for a few Fluid-Fluid neighbours along x.
  int checked = 0;
  for (std::size_t a = 0; a + 1 < n && checked < 50; ++a) {
    const std::size_t c = cells[a];
    const int i = int(c % nx), j = int((c / nx) % ny), k = int(c / (std::size_t(nx) * ny));
    if (i + 1 < nx && kind(i + 1, j, k) == kF) {
      const std::size_t b = std::size_t(std::find(cells.begin(), cells.end(), c + 1) - cells.begin());
      EXPECT_EQ(A[a * n + b], -double(w.x(i + 1, j, k)));
      ++checked;
    }
  }
  EXPECT_GT(checked, 10);
  // Eigenvalues by Jacobi rotations would be long; instead: x.Ax > 0 for random x orthogonal to the
  // enclosed constants, and A times an enclosed constant is 0 (the null space is exactly those).
  std::mt19937 gen(5);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  Array3d x, z;
  x.resize(nx, ny, nz, 0.0);
  z.resize(nx, ny, nz, 0.0);
  for (int trial = 0; trial < 20; ++trial) {
    for (std::size_t c = 0; c < x.size(); ++c) x.data[c] = s.isFluid(c) ? d(gen) : 0.0;
    for (std::size_t c = 0; c < z.size(); ++c) z.data[c] = s.isFluid(c) ? d(gen) : 0.0;
    removeEnclosedMeans(s, x.ptr());
    applyPoisson(s, x.ptr(), y.ptr());
    double xAx = 0, xx = 0, zAx = 0;
    for (std::size_t c = 0; c < x.size(); ++c) { xAx += x.data[c] * y.data[c]; xx += x.data[c] * x.data[c]; zAx += z.data[c] * y.data[c]; }
    EXPECT_GT(xAx, 1e-6 * xx);
    Array3d az;
    az.resize(nx, ny, nz, 0.0);
    applyPoisson(s, z.ptr(), az.ptr());
    double xAz = 0;
    for (std::size_t c = 0; c < x.size(); ++c) xAz += x.data[c] * az.data[c];
    EXPECT_NEAR(zAx, xAz, 1e-12 * (std::fabs(zAx) + 1.0));
  }
  for (int comp = 0; comp < s.enclosedComponentCount(); ++comp) {
    std::fill(x.data.begin(), x.data.end(), 0.0);
    for (std::size_t r = s.enclosedOffsets[comp]; r < s.enclosedOffsets[comp + 1]; ++r)
      for (std::uint32_t l = 0; l < s.enclosedRuns[r].length; ++l) x.data[s.enclosedRuns[r].begin + l] = 1.0;
    applyPoisson(s, x.ptr(), y.ptr());
    for (std::size_t c = 0; c < y.size(); ++c) ASSERT_NEAR(y.data[c], 0.0, 1e-12) << "component " << comp;
  }
}

TEST(PoissonWeights, ClosedSheetSplitsAClosedBoxOnEachAxis) {
  // All Fluid, all Walls: one enclosed component; a full plane of zero-weight faces normal to x, y or z makes
  // two (split rows along x, rows joined only through open faces along y and z); a one-face hole rejoins them.
  const int n = 12, cut = 5;
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  Array3u8 kind;
  kind.resize(n, n, n, kF);
  for (int axis = 0; axis < 3; ++axis) {
    FaceWeights w = unitWeights(n, n, n);
    Array3f& a = axis == 0 ? w.x : (axis == 1 ? w.y : w.z);
    for (int q = 0; q < n; ++q)
      for (int p = 0; p < n; ++p) {
        if (axis == 0) a(cut, p, q) = 0.0f;
        else if (axis == 1) a(p, cut, q) = 0.0f;
        else a(p, q, cut) = 0.0f;
      }
    PoissonSystem s;
    buildPoissonSystem(kind, bc, s, 1.0f, &w);
    SCOPED_TRACE(axis);
    ASSERT_EQ(s.enclosedComponentCount(), 2);
    EXPECT_EQ(s.enclosedCellCounts[0], std::size_t(cut) * n * n);
    EXPECT_EQ(s.enclosedCellCounts[1], std::size_t(n - cut) * n * n);
    // Cells next to the sheet lose one face from their diagonal.
    const int i = axis == 0 ? cut : 3, j = axis == 1 ? cut : 3, k = axis == 2 ? cut : 3;
    EXPECT_EQ(s.diag(i, j, k), 5.0f);
    if (axis == 0) a(cut, 7, 2) = 0.5f;
    else if (axis == 1) a(7, cut, 2) = 0.5f;
    else a(7, 2, cut) = 0.5f;
    buildPoissonSystem(kind, bc, s, 1.0f, &w);
    EXPECT_EQ(s.enclosedComponentCount(), 1);
  }
}

TEST(PoissonWeights, UnitWeightsGiveTheUnitSystemBitForBit) {
  const Array3u8 kind = randomKinds(17, 13, 11, 0.7, 0.15, 31);
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  bc[int(Side::YMax)] = BoundaryKind::Open;
  const FaceWeights w = unitWeights(17, 13, 11);
  PoissonSystem unit, weighted;
  buildPoissonSystem(kind, bc, unit, 1.3333334f);
  buildPoissonSystem(kind, bc, weighted, 1.3333334f, &w);
  EXPECT_FALSE(unit.weighted);
  EXPECT_TRUE(weighted.weighted);
  EXPECT_EQ(std::memcmp(unit.diag.ptr(), weighted.diag.ptr(), unit.diag.size() * sizeof(float)), 0);
  EXPECT_EQ(std::memcmp(unit.invDiag.ptr(), weighted.invDiag.ptr(), unit.invDiag.size() * sizeof(float)), 0);
  EXPECT_TRUE(unit.component == weighted.component);
  EXPECT_TRUE(unit.enclosedCellCounts == weighted.enclosedCellCounts);
  Array3d x, yu, yw;
  x.resize(17, 13, 11, 0.0);
  yu = x; yw = x;
  std::mt19937 gen(3);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  for (std::size_t c = 0; c < x.size(); ++c) x.data[c] = unit.isFluid(c) ? d(gen) : 0.0;
  applyPoisson(unit, x.ptr(), yu.ptr());
  applyPoisson(weighted, x.ptr(), yw.ptr());
  EXPECT_EQ(std::memcmp(yu.ptr(), yw.ptr(), yu.size() * sizeof(double)), 0);
  // An empty FaceWeights is the unit system.
  FaceWeights none;
  PoissonSystem e;
  buildPoissonSystem(kind, bc, e, 1.3333334f, &none);
  EXPECT_FALSE(e.weighted);
}

TEST(PoissonWeights, GhostFluidTermIsFaceWeightOverTheta) {
  // A Fluid column under Air: the Fluid cell below the surface has theta = 0.25 on its +y face.
  const int n = 6;
  Array3u8 kind;
  kind.resize(n, n, n, kF);
  Array3f phi;
  phi.resize(n, n, n, -1.0f);
  for (int k = 0; k < n; ++k)
    for (int i = 0; i < n; ++i) {
      for (int j = 4; j < n; ++j) { kind(i, j, k) = kA; phi(i, j, k) = 1.0f; }
      phi(i, 3, k) = -0.25f;
      phi(i, 4, k) = 0.75f;
    }
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  FaceWeights w = randomWeights(n, n, n, 0.5f, 2.0f, 0.0, 9);
  w.y(2, 4, 2) = 0.0f;  // a closed surface face: no Dirichlet term there
  PoissonSystem s;
  buildPoissonSystem(kind, bc, s, 1.0f, &w);
  applyGhostFluid(s, phi);
  for (int k = 1; k < n - 1; ++k)
    for (int i = 1; i < n - 1; ++i) {
      float expect = 0.0f;
      for (int f = 0; f < 6; ++f) {
        const float wf = faceWeight(w, i, 3, k, f);
        if (wf == 0.0f) continue;
        expect += f == 3 ? wf * ghostFluidWeight(-0.25f, 0.75f) : wf;
      }
      EXPECT_FLOAT_EQ(s.diag(i, 3, k), expect) << i << "," << k;
    }
  EXPECT_FLOAT_EQ(ghostFluidWeight(-0.25f, 0.75f), 4.0f);
}

// A Fluid cell whose centre lies on the surface (phi -1e-9) with Air above it (phi 1) and beside it (phi
// 1e-5): the per-face clamp gave both faces 1/thetaMin; the per-cell one lifts the cell to the depth at
// which the face above takes theta = thetaMin, so the faces beside it weigh about 1 (the surface there is
// at the Air cells' centres). A cell deeper than that keeps its phi.
TEST(PoissonGhostFluid, TheClampLiftsTheWholeCellNotEachFace) {
  const int n = 3;
  Array3u8 kind;
  kind.resize(n, n, n, kA);
  Array3f phi;
  phi.resize(n, n, n, 1e-5f);
  const std::size_t c = 1 + 3 * 1 + 9 * 1, above = c + 3, below = c - 3;
  kind.data[c] = kind.data[below] = kF;
  phi.data[c] = -1e-9f;
  phi.data[below] = -1.0f;
  phi.data[above] = 1.0f;
  const float t = kGhostFluidThetaMin;
  const float pc = ghostFluidCellPhi(phi.ptr(), kind.ptr(), n, n, n, c, t);
  EXPECT_FLOAT_EQ(pc, -t / (1 - t));
  EXPECT_NEAR(ghostFluidWeight(pc, phi.data[above], t), 1.0f / t, 1e-3f / t);
  EXPECT_NEAR(ghostFluidWeight(pc, 1e-5f, t), 1.0f, 0.1f);
  EXPECT_FLOAT_EQ(ghostFluidWeight(phi.data[c], 1e-5f, t), 1.0f / t) << "the per-face clamp alone";
  phi.data[c] = -0.25f;
  EXPECT_EQ(ghostFluidCellPhi(phi.ptr(), kind.ptr(), n, n, n, c, t), -0.25f);
  // The operator reads the lifted value.
  PoissonSystem s;
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  phi.data[c] = -1e-9f;
  buildPoissonSystem(kind, bc, s);
  applyGhostFluid(s, phi);
  float expect = 1.0f;  // the Fluid cell below
  for (const std::size_t nb : {c - 1, c + 1, c - 9, c + 9, above}) expect += ghostFluidWeight(pc, phi.data[nb], t);
  EXPECT_FLOAT_EQ(s.diag.data[c], expect);
  EXPECT_LT(s.diag.data[c], 1.0f / t + 6.0f);
}

TEST(PoissonWeights, InvalidWeightsAreRejectedNamingTheFace) {
  const int n = 5;
  Array3u8 kind;
  kind.resize(n, n, n, kF);
  DomainBoundary bc;
  bc.fill(BoundaryKind::Wall);
  PoissonSystem s;
  auto message = [&](const FaceWeights& w) {
    try { buildPoissonSystem(kind, bc, s, 1.0f, &w); } catch (const std::invalid_argument& e) { return std::string(e.what()); }
    return std::string("no exception");
  };
  FaceWeights w = unitWeights(n, n, n);
  w.y(2, 3, 1) = -0.5f;
  EXPECT_NE(message(w).find("y(2,3,1)"), std::string::npos) << message(w);
  w = unitWeights(n, n, n);
  w.z(4, 0, 5) = std::nanf("");
  EXPECT_NE(message(w).find("z(4,0,5)"), std::string::npos) << message(w);
  w = unitWeights(n, n, n);
  w.x(5, 4, 4) = INFINITY;
  EXPECT_NE(message(w).find("x(5,4,4)"), std::string::npos) << message(w);
  w = unitWeights(n, n, n);
  w.x.resize(n, n, n, 1.0f);  // the cell layout, not the x-face layout
  EXPECT_NE(message(w).find("FaceWeights::x"), std::string::npos) << message(w);
}

}  // namespace
}  // namespace mb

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

}  // namespace
}  // namespace mb

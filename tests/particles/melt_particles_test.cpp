// The particles a melting solid holds (engine/particles/melt_particles.h): seeded at the particle level
// set's density, they measure the solid's volume; the ones the front has passed by their radius, and
// only those, are found by the band-only scan.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "engine/levelset/shape.h"
#include "engine/mesh/material_grid.h"
#include "engine/particles/melt_particles.h"

namespace mb {
namespace {

struct Ball {
  ShapeDef shape;
  BccLattice lattice;
  MaterialGrid phi;
  GridShape fluid;
  explicit Ball(double radius, int cells) {
    shape.kind = ShapeKind::Sphere;
    shape.center = Vec3d(0.51, 0.49, 0.5);
    shape.radius = radius;
    lattice = bccLatticeAround(shape.center - Vec3d::Constant(radius), shape.center + Vec3d::Constant(radius), 0.04, 2);
    const Vec3i pts = lattice.cells * lattice.unitsPerCell() + Vec3i::Ones();
    buildMaterialGrid(pts, lattice.unit(), float(lattice.h0 + 4 * lattice.unit()),
                      [&](const Vec3i& l) { return signedDistance(shape, lattice.position(l)); }, phi);
    fluid.nx = fluid.ny = fluid.nz = cells;
    fluid.dx = 1.0 / cells;
  }
};

TEST(MeltParticles, SeededParticlesMeasureTheSolidsVolumeAndSitInsideIt) {
  const Ball b(0.2, 48);
  ParticleLevelSetOptions opt;
  MeltParticleArrays p;
  const std::size_t n = seedMeltParticles(b.phi, b.lattice, b.fluid, opt, 7, p);
  const double volume = 4.0 / 3.0 * std::numbers::pi * 0.2 * 0.2 * 0.2;
  const double carried = double(n) * std::pow(b.fluid.dx, 3) / opt.particlesPerCell;
  std::printf("[seed] %zu particles carry %.6e m^3 for a ball of %.6e (%+.3f%%)\n", n, carried, volume,
              100 * (carried / volume - 1));
  // The R3 sequence: only the cells the surface cuts contribute an error, well below independent draws'
  // 1/sqrt(n) = 0.1%.
  EXPECT_NEAR(carried / volume, 1.0, 0.002);
  for (std::size_t i = 0; i < n; ++i) {
    const double phi = sampleMaterialPhi(b.phi, b.lattice, p.position[i].cast<double>());
    ASSERT_LT(phi, 0.0);
    EXPECT_NEAR(p.radius[i], std::clamp(-phi, 0.1 * b.fluid.dx, 0.5 * b.fluid.dx), 1e-6);
  }
  // The same draw for the same key; another key draws other points.
  MeltParticleArrays q;
  seedMeltParticles(b.phi, b.lattice, b.fluid, opt, 7, q);
  EXPECT_EQ(p.position, q.position);
  seedMeltParticles(b.phi, b.lattice, b.fluid, opt, 8, q);
  EXPECT_NE(p.position, q.position);
}

// After the front has moved, the scan over the band's tiles finds exactly what a scan of every particle
// finds (phi > r), in ascending order, and compaction keeps the others in order.
TEST(MeltParticles, TheBandScanFindsExactlyTheParticlesTheFrontPassed) {
  Ball b(0.2, 40);
  ParticleLevelSetOptions opt;
  MeltParticleArrays p;
  seedMeltParticles(b.phi, b.lattice, b.fluid, opt, 1, p);
  MeltParticleIndex index;
  indexMeltParticles(b.phi, b.lattice, p, index);
  MeltScanWorkspace ws;
  for (int round = 0; round < 3; ++round) {
    shiftBand(b.phi, float(0.3 * b.fluid.dx));
    std::vector<std::uint32_t> found, brute;
    findEscapedMeltParticles(b.phi, b.lattice, p, index, ws, found);
    for (std::size_t i = 0; i < p.size(); ++i)
      if (p.radius[i] >= 0 && sampleMaterialPhi(b.phi, b.lattice, p.position[i].cast<double>()) > p.radius[i])
        brute.push_back(std::uint32_t(i));
    std::printf("[scan] round %d: %zu of %zu particles left the solid\n", round, found.size(), p.size());
    EXPECT_GT(found.size(), 0u);
    EXPECT_EQ(found, brute);
    for (std::uint32_t i : found) p.radius[i] = -1;
  }
  MeltParticleArrays before = p;
  const std::size_t removed = compactMeltParticles(b.phi, b.lattice, p, index);
  std::size_t w = 0;
  for (std::size_t i = 0; i < before.size(); ++i)
    if (before.radius[i] >= 0) {
      ASSERT_LT(w, p.size());
      EXPECT_EQ(p.position[w].x(), before.position[i].x());
      ++w;
    }
  EXPECT_EQ(w, p.size());
  EXPECT_EQ(removed, before.size() - p.size());
  EXPECT_TRUE(index.valid);
  EXPECT_EQ(index.indexedSize, p.size());
}

}  // namespace
}  // namespace mb

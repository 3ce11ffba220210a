// Checks of the BCC red-green tetrahedral mesh and its embedded surface (issue 4; Losasso et al. 2006
// section IV; Molino et al. 2003): conformity after green closure, element quality within the BCC
// bounds, the enclosed volume of an embedded torus, watertightness, node transfer and determinism.
#include "engine/mesh/tet_mesh.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <tbb/global_control.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>

#include <Eigen/Geometry>

#include "engine/levelset/shape.h"
#include "engine/mesh/lattice_map.h"
#include "engine/mesh/marching_tets.h"

namespace mb {
namespace {

constexpr double kR = 0.3, kr = 0.1;

ShapeDef torus(const Vec3d& c = Vec3d(0.02, -0.01, 0.03), double r = kr) {
  ShapeDef s;
  s.kind = ShapeKind::Torus;
  s.center = c;
  s.axis = Vec3d(0, 0, 1);
  s.radius = kR;
  s.minorRadius = r;
  return s;
}

TetMesh torusMesh(double h0, int depth, const ShapeDef& s = torus(), double band = 1.0) {
  // A fixed lattice (not fitted to this torus) so that meshes of moved tori share it.
  const BccLattice lat = bccLatticeAround(Vec3d::Constant(-0.45), Vec3d::Constant(0.45), h0, depth, 2);
  TetRefineParams p;
  p.bandFactor = band;
  return buildTetMesh(lat, [&](const Vec3d& x) { return signedDistance(s, x); }, p);
}

std::int64_t det(const Vec3i& a, const Vec3i& b, const Vec3i& c) {
  return std::int64_t(a.x()) * (std::int64_t(b.y()) * c.z() - std::int64_t(b.z()) * c.y()) -
         std::int64_t(a.y()) * (std::int64_t(b.x()) * c.z() - std::int64_t(b.z()) * c.x()) +
         std::int64_t(a.z()) * (std::int64_t(b.x()) * c.y() - std::int64_t(b.y()) * c.x());
}

// The default torus mesh: coarse cubes of 0.04, one level of refinement near the boundary.
const TetMesh& sharedMesh() {
  static const TetMesh m = torusMesh(0.04, 1);
  return m;
}

// A thick object (sphere joined with a box) refined three levels near its boundary: its interior
// stays coarse, so the closure makes greens of every kind inside the kept mesh.
const TetMesh& thickMesh() {
  static const TetMesh m = [] {
    ShapeDef s;
    s.kind = ShapeKind::Union;
    ShapeDef a;
    a.kind = ShapeKind::Sphere;
    a.center = Vec3d(-0.05, 0.02, 0.0);
    a.radius = 0.3;
    ShapeDef b;
    b.kind = ShapeKind::Box;
    b.center = Vec3d(0.12, -0.03, 0.05);
    b.halfExtents = Vec3d(0.25, 0.12, 0.2);
    s.children = {a, b};
    const BccLattice lat = bccLatticeAround(Vec3d::Constant(-0.45), Vec3d::Constant(0.45), 0.1, 3, 2);
    TetRefineParams p;
    p.bandFactor = 0.5;
    return buildTetMesh(lat, [&](const Vec3d& x) { return signedDistance(s, x); }, p);
  }();
  return m;
}

void expectConforming(const TetMesh& m) {
  std::printf("torus mesh: %zu nodes, %zu tets, %zu red-hierarchy tets\n", m.nodeCount(), m.tetCount(), m.redTets.size());
  ASSERT_GT(m.tetCount(), 1000u);
  std::size_t greens = 0, reds = 0;
  for (auto c : m.tetColor) (c == ElementColor::Green ? greens : reds)++;
  EXPECT_GT(greens, 0u);
  EXPECT_GT(reds, 0u);
  // Positive volumes, exactly, in lattice units.
  for (const auto& t : m.tets) {
    const Vec3i& x0 = m.nodeLattice[t[0]];
    ASSERT_GT(det(m.nodeLattice[t[1]] - x0, m.nodeLattice[t[2]] - x0, m.nodeLattice[t[3]] - x0), 0);
  }
  // Faces: each in at most two elements, with opposite orientations; a face in one element only is a
  // boundary face and must lie outside (all nodes phi >= 0), i.e. next to a dropped element.
  std::map<std::array<int, 3>, std::vector<int>> faces;  // sorted face -> orientation signs
  std::map<std::array<int, 3>, std::vector<int>> faceLevels;
  static constexpr int kF[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};  // outward for positive tets
  for (std::size_t e = 0; e < m.tetCount(); ++e)
    for (const auto& f : kF) {
      const auto& t = m.tets[e];
      std::array<int, 3> v = {t[f[0]], t[f[1]], t[f[2]]};
      // Orientation sign: parity of the sort permutation.
      int sign = 1;
      for (int i = 0; i < 3; ++i)
        for (int j = i + 1; j < 3; ++j)
          if (v[i] > v[j]) sign = -sign;
      std::sort(v.begin(), v.end());
      faces[v].push_back(sign);
      faceLevels[v].push_back(m.tetLevel[e]);
    }
  std::size_t interior = 0, boundary = 0;
  for (const auto& [f, s] : faces) {
    ASSERT_LE(s.size(), 2u);
    if (s.size() == 2) {
      EXPECT_EQ(s[0] + s[1], 0) << "shared face with the same orientation twice";
      EXPECT_LE(std::abs(faceLevels[f][0] - faceLevels[f][1]), 1) << "face neighbours two levels apart";
      ++interior;
    } else {
      ++boundary;
      for (int v : f) ASSERT_GE(m.nodePhi[v], 0.0f) << "open face inside the object";
    }
  }
  std::printf("faces: %zu interior, %zu boundary\n", interior, boundary);
  // No hanging nodes: no node at the midpoint or quarter points of any edge, or inside any face.
  LatticeMap nodes(m.nodeCount());
  for (std::size_t i = 0; i < m.nodeCount(); ++i) {
    bool ins;
    nodes.insert(latticeKey(m.nodeLattice[i]), int(i), ins);
  }
  auto isNode = [&](const Vec3i& sum, int den) {
    if (sum.x() % den || sum.y() % den || sum.z() % den) return false;
    return nodes.find(latticeKey(Vec3i(sum / den))) >= 0;
  };
  for (const auto& t : m.tets)
    for (int a = 0; a < 4; ++a)
      for (int b = a + 1; b < 4; ++b) {
        const Vec3i& x = m.nodeLattice[t[a]];
        const Vec3i& y = m.nodeLattice[t[b]];
        ASSERT_FALSE(isNode(x + y, 2)) << "hanging node at an edge midpoint";
        ASSERT_FALSE(isNode(3 * x + y, 4)) << "hanging node at an edge quarter point";
        for (int c = b + 1; c < 4; ++c) {
          const Vec3i& z = m.nodeLattice[t[c]];
          ASSERT_FALSE(isNode(2 * x + y + z, 4) || isNode(x + 2 * y + z, 4) || isNode(x + y + 2 * z, 4))
              << "hanging node inside a face";
        }
      }
  // Every green element refines a red leaf of the hierarchy, one level only.
  for (std::size_t e = 0; e < m.tetCount(); ++e) {
    const int r = m.tetRed[e];
    EXPECT_LT(m.redFirstChild[r], 0);
    EXPECT_EQ(m.redLevel[r], m.tetLevel[e]);
  }
  // Lattice parity per level. The level-l BCC lattice has cube edge s = 2^(maxDepth + 1 - l) units: its
  // points are the cube corners (every coordinate = 0 mod s) and the cube centres (every coordinate =
  // s/2 mod s). A node that appeared at level l is such a point and (l > 0) not one of level l - 1's.
  // A red tetrahedron of level l joins two corners and two centres of that lattice (an edge of each
  // cubic sublattice); a green one splits a red leaf at its edges' midpoints, level-(l + 1) points.
  const int depth = m.lattice.maxDepth;
  auto parity = [&](const Vec3i& x, int level) {  // 0: corner, 1: centre, -1: not a point of that lattice
    const int sz = 1 << (depth + 1 - level), h = sz / 2;
    auto mod = [&](int c) { return ((c % sz) + sz) % sz; };
    if (mod(x.x()) == 0 && mod(x.y()) == 0 && mod(x.z()) == 0) return 0;
    if (mod(x.x()) == h && mod(x.y()) == h && mod(x.z()) == h) return 1;
    return -1;
  };
  for (std::size_t i = 0; i < m.nodeCount(); ++i) {
    const int l = m.nodeLevel[i];
    ASSERT_LE(l, depth);
    ASSERT_GE(parity(m.nodeLattice[i], l), 0) << "node " << i << " of level " << l << " off its lattice";
    if (l > 0) ASSERT_LT(parity(m.nodeLattice[i], l - 1), 0) << "node " << i << " already on level " << l - 1;
  }
  for (std::size_t e = 0; e < m.tetCount(); ++e) {
    const int l = m.tetLevel[e];
    const bool green = m.tetColor[e] == ElementColor::Green;
    int corners = 0, centres = 0;
    for (int k = 0; k < 4; ++k) {
      const int n = m.tets[e][k];
      ASSERT_LE(m.nodeLevel[n], l + (green ? 1 : 0)) << "element " << e << " of level " << l;
      const int p = parity(m.nodeLattice[n], green ? l + 1 : l);
      ASSERT_GE(p, 0) << "element " << e << " of level " << l << ": node off the lattice";
      (p == 0 ? corners : centres)++;
    }
    if (!green) {
      EXPECT_EQ(corners, 2) << "red element " << e << " of level " << l;
      EXPECT_EQ(centres, 2) << "red element " << e << " of level " << l;
    }
  }
}

TEST(TetMesh, ConformingAfterGreenClosure) {
  expectConforming(sharedMesh());
  expectConforming(thickMesh());
  std::array<std::size_t, 8> byLevel{};
  for (auto l : thickMesh().tetLevel) byLevel[l]++;
  std::printf("thick mesh tets by level: %zu %zu %zu %zu\n", byLevel[0], byLevel[1], byLevel[2], byLevel[3]);
  EXPECT_GT(byLevel[0], 0u);
  EXPECT_GT(byLevel[3], 0u);
}

TEST(TetMesh, RefinementStaysNearTheBoundary) {
  // Adaptivity: the finest elements hug the boundary and the deep interior stays coarse; a closure
  // that cascades (as it does with too strict green rules) refines far from the surface and fails.
  const TetMesh& m = thickMesh();
  double farthestFine = 0.0, nearestCoarse = 1e9;
  for (std::size_t e = 0; e < m.tetCount(); ++e) {
    double phi = 0.0;
    for (int k = 0; k < 4; ++k) phi += 0.25 * m.nodePhi[m.tets[e][k]];
    if (m.tetLevel[e] == m.lattice.maxDepth) farthestFine = std::max(farthestFine, std::abs(phi));
    if (m.tetLevel[e] == 0) nearestCoarse = std::min(nearestCoarse, std::abs(phi));
  }
  std::printf("finest tets within %.4f of the boundary, coarse tets from %.4f (h0 = %.2f)\n", farthestFine,
              nearestCoarse, m.lattice.h0);
  EXPECT_LT(farthestFine, 0.5 * m.lattice.h0);
  EXPECT_GT(nearestCoarse, 0.5 * m.lattice.h0);
}

TEST(TetMesh, DihedralAnglesWithinBccBounds) {
  const TetMesh& m = thickMesh();
  double lo[2] = {180, 180}, hi[2] = {0, 0};
  for (std::size_t e = 0; e < m.tetCount(); ++e) {
    const auto& t = m.tets[e];
    auto x = [&](int k) { return m.lattice.position(m.nodeLattice[t[k]]); };
    const auto ang = tetDihedralAngles(x(0), x(1), x(2), x(3));
    const int c = int(m.tetColor[e]);
    for (double a : ang) {
      lo[c] = std::min(lo[c], a * 180 / std::numbers::pi);
      hi[c] = std::max(hi[c], a * 180 / std::numbers::pi);
    }
  }
  std::printf("dihedral angles: red [%.3f, %.3f] deg, green [%.3f, %.3f] deg\n", lo[0], hi[0], lo[1], hi[1]);
  // Red BCC tetrahedra at every level are congruent: dihedral angles 60 and 90 degrees exactly.
  EXPECT_NEAR(lo[0], 60.0, 1e-6);
  EXPECT_NEAR(hi[0], 90.0, 1e-6);
  // Green children of BCC tetrahedra (the three patterns of Molino et al. 2003) are lattice shapes
  // too; their extremes are 30 degrees and 90 + atan(1/2) = 116.565 degrees. A wrong split (e.g. the
  // inner octahedron cut along a long diagonal) gives other angles and fails here.
  EXPECT_GE(lo[1], 30.0 - 1e-6);
  EXPECT_LE(hi[1], 90.0 + std::atan(0.5) * 180 / std::numbers::pi + 1e-6);
  EXPECT_GT(hi[1], 90.0 + 1e-3);  // greens exist and are not all red-shaped
}

TEST(TetMesh, EmbeddedTorusIsWatertightAndOriented) {
  const TetMesh& m = sharedMesh();
  const EmbeddedSurface s = marchingTetrahedra(m, m.nodePhi);
  ASSERT_GT(s.triangles.size(), 100u);
  std::map<std::pair<int, int>, int> directed;
  for (const auto& t : s.triangles)
    for (int k = 0; k < 3; ++k) directed[{t[k], t[(k + 1) % 3]}]++;
  std::size_t edges = 0;
  for (const auto& [e, n] : directed) {
    ASSERT_EQ(n, 1) << "directed edge used twice: inconsistent orientation";
    ASSERT_EQ(directed.count({e.second, e.first}), 1u) << "edge in only one triangle: surface not closed";
    ++edges;
  }
  // Closed, oriented surface of genus 1: V - E + F = 0.
  const long chi = long(s.vertices.size()) - long(edges / 2) + long(s.triangles.size());
  std::printf("embedded surface: %zu vertices, %zu triangles, Euler characteristic %ld\n", s.vertices.size(),
              s.triangles.size(), chi);
  EXPECT_EQ(chi, 0);
  // Every vertex reproduces its material position from its element's barycentric weights.
  for (std::size_t v = 0; v < s.vertices.size(); ++v) {
    Vec3f x = Vec3f::Zero();
    for (int k = 0; k < 4; ++k) x += s.vertexBary[v][k] * m.nodeMaterial[m.tets[s.vertexElement[v]][k]];
    ASSERT_LT((x - s.vertices[v]).norm(), 1e-6f);
  }
}

TEST(TetMesh, EmbeddedTorusVolume) {
  const TetMesh& m = sharedMesh();
  const EmbeddedSurface s = marchingTetrahedra(m, m.nodePhi);
  const double v = enclosedVolume(s.vertices, s.triangles);
  const double exact = 2.0 * std::numbers::pi * std::numbers::pi * kR * kr * kr;
  std::printf("torus volume %.6f, exact %.6f, relative error %.3e\n", v, exact, (v - exact) / exact);
  EXPECT_NEAR(v, exact, 0.005 * exact);
}

TEST(TetMesh, VolumeConvergesWithDepth) {
  // Second order in the finest spacing: each extra level cuts the error roughly by four.
  const double exact = 2.0 * std::numbers::pi * std::numbers::pi * kR * kr * kr;
  double err[3];
  for (int d = 0; d < 3; ++d) {
    const TetMesh m = torusMesh(0.05, d);
    const EmbeddedSurface s = marchingTetrahedra(m, m.nodePhi);
    err[d] = std::abs(enclosedVolume(s.vertices, s.triangles) - exact) / exact;
    std::printf("depth %d: %zu tets, volume error %.3e\n", d, m.tetCount(), err[d]);
  }
  // Measured: ratios 0.249 and 0.249 (second order: 0.25); first order would give 0.5.
  std::printf("error ratios %.3f, %.3f (second order: 0.25)\n", err[1] / err[0], err[2] / err[1]);
  EXPECT_LT(err[1], 0.3 * err[0]);
  EXPECT_LT(err[2], 0.3 * err[1]);
}

TEST(TetMesh, NodeTransferCopiesSurvivorsAndInterpolatesNewNodes) {
  // The torus moved (material added on one side, removed on the other) and thinner.
  const TetMesh& a = sharedMesh();
  const TetMesh b = torusMesh(0.04, 1, torus(Vec3d(0.05, -0.01, 0.03), 0.09));
  const NodeTransfer tr = makeNodeTransfer(a, b);
  ASSERT_EQ(tr.nodeCount(), b.nodeCount());
  // A linear field (world = affine map of material) is reproduced exactly by midpoint interpolation.
  auto field = [](const Vec3f& x) { return Vec3f(2.0f * x.x() + 0.5f, x.y() - x.z(), 0.25f * x.z() + 1.0f); };
  std::vector<Vec3f> fa(a.nodeCount()), fb(b.nodeCount(), Vec3f::Constant(-99.0f));
  for (std::size_t i = 0; i < a.nodeCount(); ++i) fa[i] = field(a.nodeMaterial[i]);
  applyNodeTransfer(tr, fa, fb);
  std::size_t survivors = 0, interpolated = 0, unresolved = 0;
  for (std::size_t i = 0; i < b.nodeCount(); ++i) {
    if (!tr.resolved[i]) { ++unresolved; continue; }
    if (tr.survivor[i] >= 0) {
      ++survivors;
      EXPECT_EQ(a.nodeLattice[tr.survivor[i]], b.nodeLattice[i]);
      EXPECT_EQ(fb[i], fa[tr.survivor[i]]);
    } else {
      ++interpolated;
    }
    EXPECT_LT((fb[i] - field(b.nodeMaterial[i])).norm(), 1e-5f);
  }
  std::printf("transfer: %zu survivors, %zu interpolated, %zu unresolved\n", survivors, interpolated, unresolved);
  EXPECT_GT(survivors, b.nodeCount() / 2);
  EXPECT_GT(interpolated, 0u);
}

TEST(TetMesh, SameMeshAtOneAndTwoThreads) {
  TetMesh m1, m2;
  {
    tbb::global_control c(tbb::global_control::max_allowed_parallelism, 1);
    m1 = torusMesh(0.04, 1);
  }
  {
    tbb::global_control c(tbb::global_control::max_allowed_parallelism, 2);
    m2 = torusMesh(0.04, 1);
  }
  EXPECT_EQ(m1.tets, m2.tets);
  EXPECT_EQ(m1.nodeLattice, m2.nodeLattice);
  EXPECT_EQ(m1.nodePhi, m2.nodePhi);
}

// The embedded volume of an element, against the reference tet's analytic values: {x < s} (three nodes
// inside) is 1/6 - (1 - s)^3 / 6, {x + y < s} (two inside) is s^2/2 - s^3/3, {x > 1 - s} (one inside)
// is s^3 / 6; and inside plus outside is the whole, in every node order.
TEST(TetInsideVolume, MatchesTheReferenceTetsAnalyticVolumes) {
  const std::array<Vec3d, 4> x = {Vec3d(0, 0, 0), Vec3d(1, 0, 0), Vec3d(0, 1, 0), Vec3d(0, 0, 1)};
  for (double s : {0.1, 0.37, 0.5, 0.9}) {
    auto phiOf = [&](auto f) {
      std::array<double, 4> p;
      for (int a = 0; a < 4; ++a) p[a] = f(x[a]);
      return p;
    };
    const auto three = phiOf([&](const Vec3d& q) { return q.x() - s; });
    const auto two = phiOf([&](const Vec3d& q) { return q.x() + q.y() - s; });
    const auto one = phiOf([&](const Vec3d& q) { return (1 - s) - q.x(); });
    EXPECT_NEAR(tetInsideVolume(x, three), 1.0 / 6 - std::pow(1 - s, 3) / 6, 1e-14) << s;
    EXPECT_NEAR(tetInsideVolume(x, two), s * s / 2 - s * s * s / 3, 1e-14) << s;
    EXPECT_NEAR(tetInsideVolume(x, one), s * s * s / 6, 1e-14) << s;
    // Node order and complement.
    for (const auto& phi : {three, two, one}) {
      std::array<int, 4> perm = {0, 1, 2, 3};
      do {
        std::array<Vec3d, 4> xp;
        std::array<double, 4> pp, np;
        for (int a = 0; a < 4; ++a) {
          xp[a] = x[perm[a]];
          pp[a] = phi[perm[a]];
          np[a] = -phi[perm[a]];
        }
        EXPECT_NEAR(tetInsideVolume(xp, pp), tetInsideVolume(x, phi), 1e-14);
        EXPECT_NEAR(tetInsideVolume(xp, pp) + tetInsideVolume(xp, np), 1.0 / 6, 1e-14);
      } while (std::next_permutation(perm.begin(), perm.end()));
    }
  }
}

}  // namespace
}  // namespace mb

#pragma once
/// \file
/// Cloth collisions after Bridson, Fedkiw, Anderson 2002, "Robust treatment of collisions, contact and
/// friction for cloth animation" (BFA02): kinematic obstacles given as signed distances (ShapeDef),
/// proximity repulsion impulses between the cloth's own point-triangle and edge-edge pairs (BFA02
/// section 7.2), continuous collision detection of the linear trajectories over the step (section 6)
/// with impulses, and rigid impact zones as the fail-safe (section 7.4). Broad phase: a bounding volume
/// tree of the triangles (built per mesh, refit per pass) traversed against itself, each triangle
/// testing the vertices and edges it represents (representative triangles), skipping the self tests of
/// connected patches whose normal cones over the step are narrow (Volino and Magnenat-Thalmann 1994),
/// over swept boxes seen from a frame moving with the cloth's mean velocity; one candidate list serves the proximity pass and
/// the continuous passes while no end point moved by more than h / 2 since it was found. Every pass is
/// a parallel loop over fixed blocks (or fixed node pairs of the trees) whose outputs are concatenated
/// in order, and impulses are applied in that order, so the result is bit-identical at any thread count.
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Geometry>

#include "engine/grid/grid.h"
#include "engine/levelset/shape.h"

namespace mb {

/// Closest point of triangle (a, b, c) to p: distance and barycentric weights of that point.
struct PointTriangleClosest {
  double distance = 0;
  std::array<double, 3> bary{1, 0, 0};
};
PointTriangleClosest closestPointTriangle(const Vec3d& p, const Vec3d& a, const Vec3d& b, const Vec3d& c);

/// Closest points of segments a0-a1 and b0-b1: distance and parameters s (on a), t (on b) in [0, 1].
struct SegmentClosest {
  double distance = 0;
  double s = 0, t = 0;
};
SegmentClosest closestSegmentSegment(const Vec3d& a0, const Vec3d& a1, const Vec3d& b0, const Vec3d& b1);

/// A contact of four points: relative velocity sum_i w_i v_i along `normal` (pointing from the
/// second group to the first) is what an impulse changes. Point-triangle: points (p, a, b, c),
/// w = (1, -bary). Edge-edge: (a0, a1, b0, b1), w = (1 - s, s, -(1 - t), -t).
struct Impact {
  bool hit = false;
  double time = 1;  ///< fraction of the step in [0, 1]
  Vec3d normal = Vec3d::Zero();
  std::array<double, 4> w{0, 0, 0, 0};
};

/// Continuous point-triangle test (BFA02 section 6): the four points move linearly from x0 to x1 over
/// the step; finds the earliest time the point and the triangle become coplanar (roots of the cubic)
/// with the point within `tol` of the triangle and approaching it. Points ordered (p, a, b, c).
Impact pointTriangleImpact(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol);

/// Continuous edge-edge test, same idea: points ordered (a0, a1, b0, b1).
Impact edgeEdgeImpact(const std::array<Vec3d, 4>& x0, const std::array<Vec3d, 4>& x1, double tol);

/// Uniform spatial hash of axis-aligned boxes. Each box is stored once, in the cell of its lower
/// corner; the cell edge is at least the largest box extent, so a query only visits the cells that
/// can hold an overlapping box's lower corner. Buckets are filled by a counting sort in box order
/// (deterministic); the arrays are reused between builds. The boxes are also kept in bucket order
/// (itemLo/itemHi/itemKey beside items), so that a query streams through a bucket's boxes instead of
/// gathering them from all over the box arrays.
struct SpatialHash {
  double cell = 1;
  double maxExtent = 0;
  std::uint32_t mask = 0;
  std::vector<Vec3d> lo, hi;
  std::vector<Vec3i> key;                 ///< cell of each box's lower corner
  std::vector<std::uint32_t> bucketStart;  ///< size mask + 2
  std::vector<int> items;                  ///< box ids by bucket
  std::vector<std::uint32_t> bucketOf;
  std::vector<Vec3d> itemLo, itemHi;       ///< lo, hi of items[s]
  std::vector<Vec3i> itemKey;              ///< key of items[s]
};

/// Builds the hash of boxes [lo_i, hi_i] (the hash keeps copies); minCell bounds the cell edge below.
void buildSpatialHash(SpatialHash& h, const std::vector<Vec3d>& lo, const std::vector<Vec3d>& hi, double minCell);

inline std::uint32_t spatialHashBucket(const Vec3i& c, std::uint32_t mask) {
  const std::uint32_t x = std::uint32_t(c.x()) * 73856093u ^ std::uint32_t(c.y()) * 19349663u ^
                          std::uint32_t(c.z()) * 83492791u;
  return x & mask;
}

/// Calls f(id) once for every stored box that overlaps [qlo, qhi].
template <class F>
void querySpatialHash(const SpatialHash& h, const Vec3d& qlo, const Vec3d& qhi, F&& f) {
  const std::size_t n = h.lo.size();
  if (n == 0) return;
  auto overlaps = [&](int id) {
    return (h.lo[id].array() <= qhi.array()).all() && (h.hi[id].array() >= qlo.array()).all();
  };
  const Vec3d a = (qlo.array() - h.maxExtent) / h.cell, b = qhi.array() / h.cell;
  const Vec3d ca = a.array().floor(), cb = b.array().floor();
  const double cells = (cb - ca + Vec3d::Ones()).prod();
  // A huge query (a fast vertex) would visit more cells than there are boxes: scan the boxes instead.
  if (!(cells <= double(n))) {
    for (std::size_t id = 0; id < n; ++id)
      if (overlaps(int(id))) f(int(id));
    return;
  }
  const Vec3i lo = ca.cast<int>(), hi = cb.cast<int>();
  for (int k = lo.z(); k <= hi.z(); ++k)
    for (int j = lo.y(); j <= hi.y(); ++j)
      for (int i = lo.x(); i <= hi.x(); ++i) {
        const Vec3i c(i, j, k);
        const std::uint32_t bk = spatialHashBucket(c, h.mask);
        for (std::uint32_t s = h.bucketStart[bk]; s < h.bucketStart[bk + 1]; ++s) {
          // Several cells share a bucket: only the box's own cell reports it, so once.
          if (h.itemKey[s] == c && (h.itemLo[s].array() <= qhi.array()).all() &&
              (h.itemHi[s].array() >= qlo.array()).all())
            f(h.items[s]);
        }
      }
}

/// Bounding volume hierarchy over a fixed list of primitives (the cloth's vertices, edges or
/// triangles), the broad phase of the collision passes. Its topology is built once per mesh by median
/// splits of the primitives' centres (nodes in preorder, children after their parent, leaves of a few
/// primitives); every pass only refits the boxes. A cloth barely stretches, so primitives that share
/// a subtree stay close and the refit boxes stay tight as it folds.
struct BoxTree {
  struct Node {
    int first = 0, count = 0;  ///< leaf: its items are order[first, first + count)
    int left = -1, right = -1;  ///< children (-1 for a leaf)
  };
  std::vector<Node> nodes;
  std::vector<int> order;            ///< item ids in leaf order
  std::vector<Vec3d> lo, hi;         ///< node boxes
  std::vector<Vec3d> itemLo, itemHi;  ///< item boxes in leaf order
};

/// Builds the topology over items with the given centres (leafSize items per leaf at most).
void buildBoxTree(BoxTree& t, const std::vector<Vec3d>& centres, int leafSize = 4);
/// Refits the node boxes to item boxes [lo_i, hi_i].
void refitBoxTree(BoxTree& t, const std::vector<Vec3d>& lo, const std::vector<Vec3d>& hi);
/// Calls f(a, b) for every pair of items a of ta, b of tb whose boxes overlap, or (same tree, self)
/// once for every unordered pair a != b of one tree. Serial; the collision passes split the
/// traversal into independent node pairs and run those in parallel.
void overlappingPairs(const BoxTree& ta, const BoxTree& tb, bool self, const std::function<void(int, int)>& f);

/// Settings of the collision passes (lengths in m, the paper's shells are sheets of cloth or paper).
struct ClothCollisionParams {
  double thickness = 0.004;         ///< h: proximity distance kept between cloth parts (BFA02 7.2)
  double obstacleThickness = 0.004;  ///< distance kept from obstacle surfaces
  double repulsionStiffness = 100;  ///< k of the proximity spring impulse, N/m (BFA02 eq. in 7.2)
  double friction = 0.3;            ///< Coulomb coefficient, cloth-cloth and cloth-obstacle
  double ccdTolerance = 1e-4;       ///< distance at coplanarity that counts as a collision (m)
  int impulseIterations = 5;        ///< CCD passes with pairwise impulses before impact zones
  int zoneIterations = 100;         ///< impact zone passes before the last-resort stop
  bool selfCollision = true;
  std::size_t grain = 1024;         ///< block size of the parallel loops (fixed: deterministic)
};

struct ClothCollisionStats {
  int obstacleContacts = 0;   ///< vertices pushed out of obstacles
  int proximityPairs = 0;     ///< pairs closer than the thickness that received repulsion
  int collisions = 0;         ///< CCD collisions found in the first pass
  int ccdPasses = 0;          ///< detection passes run
  int impactZones = 0;        ///< zones made rigid in the last zone pass
  bool failsafeStop = false;  ///< zones did not converge: all velocities zeroed (no motion, no crossing)
  int candidatePairs = 0;     ///< broad-phase pairs of the last candidate search
  int flatNodes = 0;          ///< tree nodes whose self test the normal cones skipped in that search
};

/// Scratch kept between steps (hash tables, pair lists, zone arrays); sizes settle after a few steps.
struct ClothCollisionWorkspace {
  BoxTree triTree;
  std::vector<std::array<int, 3>> treeTris;  ///< the mesh the tree was built for
  std::vector<std::array<int, 2>> treeEdges;
  /// Representative triangles (Curtis, Tamstorf, Manocha 2008): each vertex and each edge belongs to
  /// one of its triangles, so a pair of triangles whose boxes overlap yields each vertex-triangle and
  /// edge-edge test once. CSR by triangle.
  std::vector<int> repVertStart, repVert, repEdgeStart, repEdge;
  /// Normal cones of the triangle tree's nodes over the step (Volino and Magnenat-Thalmann 1994): axis
  /// and half angle bounding the normals of the node's triangles at every time of the step.
  std::vector<Vec3d> triNormal[3], coneAxis;
  std::vector<double> coneAngle;
  std::vector<Vec3d> coneX1;                    ///< the end points the cones were computed for
  std::vector<int> leafNodes;                   ///< the tree's leaves (their cones are computed in parallel)
  std::vector<std::uint8_t> triDirty, nodeDirty, vertexMoved;
  std::vector<std::uint8_t> connected;  ///< per node: its triangles form one connected patch (by topology)
  std::vector<std::uint8_t> flat, cullParentFlat;  ///< per node: cone below the flat angle; under a flat node
  std::vector<int> culledNodes;  ///< nodes whose self test the last candidate search skipped as flat
  std::vector<Vec3d> edgeLo, edgeHi, triLo, triHi;
  struct NodePair {
    int a, b;
    bool self;
  };
  std::vector<NodePair> tasks, nextTasks;
  std::vector<Vec3d> boxLo, boxHi, x1;
  /// The broad phase's frame moves with frameVelocity (the mean velocity of the free vertices):
  /// x1Frame = x + dt (v - frameVelocity) are the step's end points seen from it.
  Vec3d frameVelocity = Vec3d::Zero();
  std::vector<Vec3d> x1Frame;
  std::vector<Vec3d> candX1;  ///< x1Frame when the candidate pairs were last found, boxes grown by candPad
  double candPad = 0;
  struct Pair {
    std::array<int, 4> v;
    bool edgeEdge;
  };
  std::vector<std::vector<Pair>> blockPairs;
  std::vector<Pair> pairs, ptPairs;
  struct Hit {
    std::array<int, 4> v;
    Impact impact;
  };
  std::vector<std::vector<Hit>> blockHits;
  std::vector<Hit> hits;
  std::vector<Vec3d> dv;
  std::vector<int> dvCount;
  std::vector<int> zoneParent, zoneId;
  std::vector<std::uint8_t> inZone;
};

/// Unique undirected edges of a triangle list, (min, max), sorted.
std::vector<std::array<int, 2>> triangleEdges(const std::vector<std::array<int, 3>>& tris);

/// Minimum signed distance over the obstacles (+inf for none).
double obstacleDistance(const std::vector<ShapeDef>& obstacles, const Vec3d& p);

/// Changes the velocities v so that over the step (x -> x + dt v) the cloth stays `obstacleThickness`
/// outside every obstacle (static kinematic shapes), with Coulomb friction on the tangential part; then,
/// if selfCollision, applies proximity repulsion and resolves all continuous collisions of the cloth
/// with itself (pairwise impulses, then impact zones). x must be free of self-intersections; the
/// trajectory x + s dt v, s in [0, 1], then is too. invMass 0 marks a pinned vertex (kept at v = 0).
ClothCollisionStats resolveClothCollisions(const std::vector<Vec3d>& x, std::vector<Vec3d>& v,
                                           const std::vector<double>& invMass,
                                           const std::vector<std::array<int, 3>>& tris,
                                           const std::vector<std::array<int, 2>>& edges,
                                           const std::vector<ShapeDef>& obstacles, double dt,
                                           const ClothCollisionParams& params, ClothCollisionWorkspace& ws);

}  // namespace mb

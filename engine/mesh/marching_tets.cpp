#include "engine/mesh/marching_tets.h"

#include <Eigen/Geometry>
#include <algorithm>

#include "engine/core/parallel.h"
#include "engine/mesh/lattice_map.h"

namespace mb {
namespace {

bool evenPermutation(const int p[4]) {
  int inv = 0;
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j) inv += p[i] > p[j];
  return inv % 2 == 0;
}

}  // namespace

EmbeddedSurface marchingTetrahedra(const TetMesh& mesh, const std::vector<float>& phi) {
  EmbeddedSurface s;
  LatticeMap edgeVertex(std::max<std::size_t>(1024, mesh.tetCount() / 4));
  // Vertex on the local edge (la, lb) of element e, created once per mesh edge.
  auto vertex = [&](int e, int la, int lb) {
    const auto& t = mesh.tets[e];
    int a = t[la], b = t[lb];
    if (a > b) { std::swap(a, b); std::swap(la, lb); }
    const std::uint64_t key = std::uint64_t(std::uint32_t(a)) | (std::uint64_t(std::uint32_t(b)) << 32);
    bool inserted;
    const int id = edgeVertex.insert(key, int(s.vertices.size()), inserted);
    if (!inserted) return id;
    // Linear zero crossing: phi_a + t (phi_b - phi_a) = 0, computed in double.
    const double fa = phi[a], fb = phi[b];
    const float tt = float(fa / (fa - fb));
    s.vertices.push_back(mesh.nodeMaterial[a] * (1.0f - tt) + mesh.nodeMaterial[b] * tt);
    s.vertexEdge.push_back({a, b});
    s.vertexT.push_back(tt);
    s.vertexElement.push_back(e);
    std::array<float, 4> w{};
    w[la] = 1.0f - tt;
    w[lb] = tt;
    s.vertexBary.push_back(w);
    return id;
  };
  auto emit = [&](int e, int v0, int v1, int v2) {
    s.triangles.push_back({v0, v1, v2});
    s.triangleElement.push_back(e);
  };
  for (std::size_t ei = 0; ei < mesh.tetCount(); ++ei) {
    const int e = int(ei);
    const auto& t = mesh.tets[e];
    int in[4], out[4], ni = 0, no = 0;
    for (int k = 0; k < 4; ++k) (phi[t[k]] < 0.0f ? in[ni++] : out[no++]) = k;
    if (ni == 0 || ni == 4) continue;
    if (ni == 1 || ni == 3) {
      // The lone vertex c and the other three in an order making (c, j, k, l) an even permutation of
      // a positively oriented tetrahedron: (x_cj, x_ck, x_cl) then faces away from c.
      const int c = ni == 1 ? in[0] : out[0];
      int p[4] = {c, 0, 0, 0}, k = 1;
      for (int q = 0; q < 4; ++q)
        if (q != c) p[k++] = q;
      if (!evenPermutation(p)) std::swap(p[2], p[3]);
      const int a = vertex(e, c, p[1]), b = vertex(e, c, p[2]), d = vertex(e, c, p[3]);
      if (ni == 1) emit(e, a, b, d);  // normal away from the inside vertex
      else emit(e, a, d, b);          // normal towards the outside vertex
    } else {
      int p[4] = {in[0], in[1], out[0], out[1]};
      if (!evenPermutation(p)) std::swap(p[2], p[3]);
      const int i = p[0], j = p[1], k = p[2], l = p[3];
      const int xik = vertex(e, i, k), xil = vertex(e, i, l), xjl = vertex(e, j, l), xjk = vertex(e, j, k);
      emit(e, xik, xil, xjl);
      emit(e, xik, xjl, xjk);
    }
  }
  return s;
}

double enclosedVolume(const std::vector<Vec3f>& vertices, const std::vector<std::array<int, 3>>& triangles) {
  return deterministicSum(triangles.size(), 8192, [&](std::size_t b, std::size_t e) {
    double acc = 0.0;
    for (std::size_t i = b; i < e; ++i) {
      const Vec3d p0 = vertices[triangles[i][0]].cast<double>(), p1 = vertices[triangles[i][1]].cast<double>(),
                  p2 = vertices[triangles[i][2]].cast<double>();
      acc += p0.dot(p1.cross(p2));
    }
    return acc / 6.0;
  });
}

namespace {
double tetVolume(const Vec3d& a, const Vec3d& b, const Vec3d& c, const Vec3d& d) {
  return std::abs((b - a).dot((c - a).cross(d - a))) / 6.0;
}
}  // namespace

double tetInsideVolume(const std::array<Vec3d, 4>& x, const std::array<double, 4>& phi) {
  int in[4], out[4], ni = 0, no = 0;
  for (int a = 0; a < 4; ++a) (phi[a] < 0 ? in[ni++] : out[no++]) = a;
  const double whole = tetVolume(x[0], x[1], x[2], x[3]);
  if (ni == 0) return 0.0;
  if (no == 0) return whole;
  // The zero crossing on edge a-b (phi[a] and phi[b] of opposite signs).
  auto cut = [&](int a, int b) { return x[a] + (phi[a] / (phi[a] - phi[b])) * (x[b] - x[a]); };
  if (ni == 1) return tetVolume(x[in[0]], cut(in[0], out[0]), cut(in[0], out[1]), cut(in[0], out[2]));
  if (ni == 3) return whole - tetVolume(x[out[0]], cut(out[0], in[0]), cut(out[0], in[1]), cut(out[0], in[2]));
  // Two inside (a, b), two outside (c, d): the prism a, P_ac, P_ad | b, P_bc, P_bd.
  const int a = in[0], b = in[1], c = out[0], d = out[1];
  const Vec3d ac = cut(a, c), ad = cut(a, d), bc = cut(b, c), bd = cut(b, d);
  return tetVolume(x[a], ac, ad, x[b]) + tetVolume(ac, ad, x[b], bd) + tetVolume(ac, x[b], bc, bd);
}

}  // namespace mb

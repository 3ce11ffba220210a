#pragma once
/// \file
/// Moving nodal data (world position, velocity, temperature, reaction coordinate, ...) from one
/// red-green mesh to the next. Losasso et al. 2006, section III: "values such as world position and
/// velocity are interpolated to new nodes as they are generated during refinement". A node that
/// survives (same lattice point) copies its old value; a new node takes the average of its parent
/// edge's two end points, recursively, so its value is a fixed weighted sum of old nodes.
#include <cstdint>
#include <vector>

namespace mb {

/// For every node of the new mesh, a weighted sum of old-mesh nodes in CSR form: node i's value is
/// sum over k in [offset[i], offset[i+1]) of weight[k] * old[source[k]]. `resolved[i]` is 0 for a
/// node that is neither an old node nor reachable through parent edges from old nodes (e.g. a coarse
/// lattice node that the old mesh had dropped); applyNodeTransfer leaves such nodes untouched so the
/// caller can fill them (for world position: the material position, or an extrapolation).
struct NodeTransfer {
  std::vector<int> offset{0};
  std::vector<int> source;
  std::vector<float> weight;
  std::vector<std::uint8_t> resolved;
  /// Index of the old node at the same lattice point, or -1 (the "surviving identity").
  std::vector<int> survivor;

  std::size_t nodeCount() const { return resolved.size(); }
};

/// Applies a transfer: `to` is resized to the new node count; unresolved entries keep their value
/// (or T() if `to` was shorter). T needs T * float and T + T (float, double, Eigen vectors).
template <class T>
void applyNodeTransfer(const NodeTransfer& tr, const std::vector<T>& from, std::vector<T>& to) {
  const std::size_t n = tr.nodeCount();
  to.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!tr.resolved[i]) continue;
    const int b = tr.offset[i], e = tr.offset[i + 1];
    if (e - b == 1 && tr.weight[b] == 1.0f) {
      to[i] = from[tr.source[b]];
      continue;
    }
    T acc = from[tr.source[b]] * tr.weight[b];
    for (int k = b + 1; k < e; ++k) acc = acc + from[tr.source[k]] * tr.weight[k];
    to[i] = acc;
  }
}

/// Builds a transfer from the red-green node hierarchy of the new mesh. `newHier[i]` is the hierarchy
/// node of new mesh node i; `hierParentA/B[h]` are the hierarchy nodes at the ends of h's parent edge
/// (-1 for lattice nodes of level 0); `hierOld[h]` is the old mesh node at h's lattice point or -1.
/// Used by makeNodeTransfer for the 2D and 3D meshes.
NodeTransfer buildNodeTransfer(const std::vector<int>& newHier, const std::vector<int>& hierParentA,
                               const std::vector<int>& hierParentB, const std::vector<int>& hierOld);

/// Persistent node identity across a remesh (Losasso et al. 2006, section III: surviving nodes keep
/// their identity): a new node that survives (tr.survivor >= 0) takes its old node's id, every other new
/// node the next fresh id, in node order (nextId is advanced). `ids` is resized to the new node count.
void assignNodeIds(const NodeTransfer& tr, const std::vector<std::int64_t>& oldIds, std::int64_t& nextId,
                   std::vector<std::int64_t>& ids);

}  // namespace mb

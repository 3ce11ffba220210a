#include "engine/mesh/node_transfer.h"

#include <algorithm>
#include <utility>

namespace mb {

NodeTransfer buildNodeTransfer(const std::vector<int>& newHier, const std::vector<int>& hierParentA,
                               const std::vector<int>& hierParentB, const std::vector<int>& hierOld) {
  using Terms = std::vector<std::pair<int, float>>;
  // Hierarchy nodes are in creation order, parents before children, so one forward pass gives every
  // node's weights as the average of its parents' (merged per old node). Only nodes that some new
  // node needs are expanded: mark them first, walking the parent edges backwards.
  const std::size_t nh = hierOld.size();
  std::vector<std::uint8_t> need(nh, 0);
  for (int h : newHier) need[h] = 1;
  for (std::size_t i = nh; i-- > 0;) {
    if (!need[i] || hierOld[i] >= 0 || hierParentA[i] < 0) continue;
    need[hierParentA[i]] = 1;
    need[hierParentB[i]] = 1;
  }
  std::vector<Terms> terms(nh);
  std::vector<std::uint8_t> ok(nh, 0);
  for (std::size_t i = 0; i < nh; ++i) {
    if (!need[i]) continue;
    if (hierOld[i] >= 0) {
      terms[i] = {{hierOld[i], 1.0f}};
      ok[i] = 1;
      continue;
    }
    const int a = hierParentA[i], b = hierParentB[i];
    if (a < 0 || !ok[a] || !ok[b]) continue;
    Terms t;
    for (const auto& [s, w] : terms[a]) t.push_back({s, 0.5f * w});
    for (const auto& [s, w] : terms[b]) t.push_back({s, 0.5f * w});
    std::sort(t.begin(), t.end());
    Terms merged;
    for (const auto& p : t) {
      if (!merged.empty() && merged.back().first == p.first) merged.back().second += p.second;
      else merged.push_back(p);
    }
    terms[i] = std::move(merged);
    ok[i] = 1;
  }
  NodeTransfer tr;
  tr.resolved.resize(newHier.size());
  tr.survivor.resize(newHier.size());
  for (std::size_t n = 0; n < newHier.size(); ++n) {
    const int h = newHier[n];
    tr.resolved[n] = ok[h];
    tr.survivor[n] = hierOld[h];
    if (ok[h])
      for (const auto& [s, w] : terms[h]) {
        tr.source.push_back(s);
        tr.weight.push_back(w);
      }
    tr.offset.push_back(int(tr.source.size()));
  }
  return tr;
}

void assignNodeIds(const NodeTransfer& tr, const std::vector<std::int64_t>& oldIds, std::int64_t& nextId,
                   std::vector<std::int64_t>& ids) {
  const std::size_t n = tr.nodeCount();
  ids.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const int s = tr.survivor[i];
    ids[i] = s >= 0 ? oldIds[std::size_t(s)] : nextId++;
  }
}

}  // namespace mb

#include "engine/core/schedule.h"

#include <tbb/flow_graph.h>

#include <algorithm>
#include <chrono>
#include <exception>
#include <mutex>
#include <set>
#include <sstream>

#include "engine/core/parallel.h"

namespace mb {

SystemError::SystemError(std::string sys, int fr, const std::string& cause)
    : std::runtime_error("system '" + sys + "', frame " + std::to_string(fr) + ": " + cause),
      system(std::move(sys)), frame(fr) {}

struct Schedule::Graph {
  tbb::flow::graph g;
  tbb::flow::broadcast_node<tbb::flow::continue_msg> start{g};
  std::vector<std::unique_ptr<tbb::flow::continue_node<tbb::flow::continue_msg>>> nodes;
  // Per-run inputs, set before start.try_put.
  World* world = nullptr;
  const StepContext* ctx = nullptr;
  std::vector<std::exception_ptr> errors;
  // The edges into each node (its direct predecessors).
  std::vector<std::vector<int>> preds;
  // stopped[i]: node i failed or was skipped this run. Written by node i alone, read only by its direct
  // successors, which the graph runs after it. (A node once read every node's error: a data race on
  // std::exception_ptr with any system running at the same time, and whether an independent system ran
  // after a failure depended on timing.)
  std::vector<char> stopped;
  // Addresses for the graph's happens-before edges, told to ThreadSanitizer (engine/core/parallel.h):
  // node i acquires each predecessor's done[p] before it starts and releases done[i] last, and run()
  // acquires every done[i] after wait_for_all (see also gStepStart).
  std::vector<char> done;
};

namespace {
// run() releases this before the start message and every node acquires it first of all, so that what came
// before run() (building the graph and the node's own closure included) happens before every system, as
// TBB guarantees. One address for all schedules, since a node reads it before its captures: it would hide
// a race only between one schedule's systems and code before another schedule's run() on another thread.
char gStepStart = 0;
}  // namespace

Schedule::Schedule() = default;
Schedule::~Schedule() = default;
Schedule::Schedule(Schedule&&) noexcept = default;
Schedule& Schedule::operator=(Schedule&&) noexcept = default;

void Schedule::add(SystemDesc desc) {
  systems_.push_back(std::move(desc));
  seconds_.push_back(0.0);
  dirty_ = true;
}

void Schedule::setAfterSystem(std::function<void(World&, const StepContext&, const SystemDesc&)> fn) {
  after_ = std::move(fn);
}

namespace {
bool touches(const std::vector<Access::Item>& items, ComponentId id) {
  return std::any_of(items.begin(), items.end(), [&](const Access::Item& it) { return it.id == id; });
}
// The components through which system b depends on the earlier system a.
std::vector<const char*> conflicts(const Access& a, const Access& b) {
  std::vector<const char*> out;
  for (const auto& w : a.writes)
    if (touches(b.reads, w.id) || touches(b.writes, w.id)) out.push_back(w.name);
  for (const auto& r : a.reads)
    if (touches(b.writes, r.id) && !touches(a.writes, r.id)) out.push_back(r.name);
  return out;
}
}  // namespace

const std::vector<std::pair<int, int>>& Schedule::edges() {
  if (dirty_) build();
  return edges_;
}

void Schedule::build() {
  const int n = static_cast<int>(systems_.size());
  // reach[i][j]: j depends on i through some path. Systems are few, so a dense closure is fine.
  std::vector<std::vector<char>> direct(n, std::vector<char>(n, 0)), reach = direct;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < j; ++i)
      if (!conflicts(systems_[i].access, systems_[j].access).empty()) direct[i][j] = 1;
  for (int j = 0; j < n; ++j)
    for (int i = j - 1; i >= 0; --i)
      if (direct[i][j]) {
        reach[i][j] = 1;
        for (int k = 0; k < i; ++k)
          if (reach[k][i]) reach[k][j] = 1;
      }
  // Transitive reduction: drop i->j when some k between them already orders i before j.
  edges_.clear();
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      if (!direct[i][j]) continue;
      bool implied = false;
      for (int k = i + 1; k < j && !implied; ++k) implied = reach[i][k] && reach[k][j];
      if (!implied) edges_.emplace_back(i, j);
    }

  graph_ = std::make_unique<Graph>();
  Graph& G = *graph_;
  G.errors.assign(n, nullptr);
  G.preds.assign(n, {});
  for (auto [a, b] : edges_) G.preds[b].push_back(a);
  G.stopped.assign(n, 0);
  G.done.assign(n, 0);
  for (int i = 0; i < n; ++i) {
    G.nodes.push_back(std::make_unique<tbb::flow::continue_node<tbb::flow::continue_msg>>(
        G.g, [this, i](const tbb::flow::continue_msg&) {
          tsanAcquire(&gStepStart);
          Graph& gr = *graph_;
          for (int p : gr.preds[i]) tsanAcquire(&gr.done[p]);
          // A failed predecessor leaves its outputs half-made: its dependents (and theirs) are skipped;
          // systems with no path from it still run.
          bool skip = false;
          for (int p : gr.preds[i]) skip = skip || gr.stopped[p];
          if (!skip) {
            const SystemDesc& s = systems_[i];
            const auto t0 = std::chrono::steady_clock::now();
            try {
              s.run(*gr.world, *gr.ctx);
              if (after_) after_(*gr.world, *gr.ctx, s);
            } catch (...) {
              gr.errors[i] = std::current_exception();
            }
            seconds_[i] += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
          }
          gr.stopped[i] = skip || gr.errors[i] != nullptr;
          tsanRelease(&gr.done[i]);
        }));
  }
  std::vector<char> hasPred(n, 0);
  for (auto [a, b] : edges_) {
    tbb::flow::make_edge(*G.nodes[a], *G.nodes[b]);
    hasPred[b] = 1;
  }
  for (int i = 0; i < n; ++i)
    if (!hasPred[i]) tbb::flow::make_edge(G.start, *G.nodes[i]);
  dirty_ = false;
}

void Schedule::run(World& world, const StepContext& ctx) {
  if (dirty_) build();
  Graph& G = *graph_;
  G.world = &world;
  G.ctx = &ctx;
  std::fill(G.errors.begin(), G.errors.end(), nullptr);
  std::fill(G.stopped.begin(), G.stopped.end(), 0);
  tsanRelease(&gStepStart);
  G.start.try_put(tbb::flow::continue_msg());
  G.g.wait_for_all();
  for (const char& d : G.done) tsanAcquire(&d);
  // Report the first failure in registration order, so the message does not depend on timing.
  for (std::size_t i = 0; i < G.errors.size(); ++i) {
    if (!G.errors[i]) continue;
    try {
      std::rethrow_exception(G.errors[i]);
    } catch (const SystemError&) {
      throw;
    } catch (const std::exception& e) {
      throw SystemError(systems_[i].name, ctx.frame, e.what());
    }
  }
}

void Schedule::resetTimers() { std::fill(seconds_.begin(), seconds_.end(), 0.0); }

std::string Schedule::dot() {
  if (dirty_) build();
  std::ostringstream os;
  os << "digraph step {\n  rankdir=TB;\n  node [shape=box, fontname=\"Helvetica\"];\n";
  for (std::size_t i = 0; i < systems_.size(); ++i) {
    const auto& s = systems_[i];
    os << "  s" << i << " [label=\"" << s.name << "\\nreads:";
    for (auto& r : s.access.reads) os << " " << r.name;
    os << "\\nwrites:";
    for (auto& w : s.access.writes) os << " " << w.name;
    os << "\"];\n";
  }
  for (auto [a, b] : edges_) {
    os << "  s" << a << " -> s" << b << " [label=\"";
    auto c = conflicts(systems_[a].access, systems_[b].access);
    for (std::size_t k = 0; k < c.size(); ++k) os << (k ? "," : "") << c[k];
    os << "\"];\n";
  }
  os << "}\n";
  return os.str();
}

}  // namespace mb

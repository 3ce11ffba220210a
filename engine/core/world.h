#pragma once
/// \file
/// The World: entities and one typed store per component type. Entities are few (a fluid domain, some
/// emitters, obstacles, solids); the data inside a component is large and laid out as plain arrays.
#include <atomic>
#include <cassert>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "engine/core/entity.h"
#include "engine/core/fields.h"

namespace mb {

using ComponentId = int;

namespace detail {
inline std::atomic<int> gNextComponentId{0};
}

/// A small integer per component type, assigned on first use. Components name themselves with a
/// `static constexpr const char* kName`.
template <class T>
ComponentId componentId() {
  static const ComponentId id = detail::gNextComponentId.fetch_add(1);
  return id;
}

/// Components may offer `void visitFields(FieldVisitor&)`; those without arrays need not.
template <class T>
concept HasFields = requires(T& t, FieldVisitor& v) { t.visitFields(v); };

class World {
 public:
  World() = default;
  World(const World&) = delete;
  World& operator=(const World&) = delete;

  /// Creates an entity. Slots of destroyed entities are reused with a bumped generation.
  Entity create(std::string name = {});
  void destroy(Entity e);
  bool alive(Entity e) const {
    return e.index < generations_.size() && generations_[e.index] == e.generation && live_[e.index];
  }
  const std::string& name(Entity e) const { return names_.at(e.index); }
  /// Live entities in creation order of their slots.
  std::vector<Entity> entities() const;

  template <class T>
  T& add(Entity e, T value) {
    checkAlive(e);
    auto& s = store<T>();
    if (s.sparse.size() <= e.index) s.sparse.resize(e.index + 1, kNone);
    if (s.sparse[e.index] != kNone) throw std::logic_error(std::string("component already present: ") + T::kName);
    s.sparse[e.index] = static_cast<std::uint32_t>(s.dense.size());
    s.dense.push_back(std::move(value));
    s.owners.push_back(e);
    return s.dense.back();
  }
  template <class T>
  T* get(Entity e) {
    if (!alive(e)) return nullptr;
    auto* s = findStore<T>();
    if (!s || e.index >= s->sparse.size() || s->sparse[e.index] == kNone) return nullptr;
    return &s->dense[s->sparse[e.index]];
  }
  template <class T>
  T& require(Entity e) {
    T* p = get<T>(e);
    if (!p) throw std::logic_error(std::string("entity lacks component ") + T::kName);
    return *p;
  }
  /// All components of type T, densely packed, with their owners (same order). Neither creates T's store
  /// when the world has none (an empty vector, never grown: components come only through add(), which
  /// is not called during a step). Systems call them while other systems run, and creating a store writes
  /// the table of stores that every get() reads: a data race ThreadSanitizer found between two systems,
  /// where a resize of the table could free it under the other's read.
  template <class T>
  std::vector<T>& all() {
    auto* s = findStore<T>();
    return s ? s->dense : emptyVector<T>();
  }
  template <class T>
  const std::vector<Entity>& owners() {
    auto* s = findStore<T>();
    return s ? s->owners : emptyVector<Entity>();
  }
  /// The single component of type T in the world (e.g. the fluid domain's grids), or nullptr.
  template <class T>
  T* single() {
    auto* s = findStore<T>();
    if (!s || s->dense.empty()) return nullptr;
    if (s->dense.size() > 1) throw std::logic_error(std::string("more than one ") + T::kName);
    return &s->dense.front();
  }

  /// Visits the arrays of every component of the given type ids (all types when ids is empty), in
  /// component-id order then entity order; prefix is "ENTITY/Component/".
  struct NamedVisitor {
    virtual ~NamedVisitor() = default;
    virtual void begin(const std::string& prefix) = 0;
    virtual FieldVisitor& fields() = 0;
  };
  void visitFields(NamedVisitor& v, const std::vector<ComponentId>& ids = {});
  const char* componentName(ComponentId id) const;

 private:
  static constexpr std::uint32_t kNone = ~0u;
  struct StoreBase {
    virtual ~StoreBase() = default;
    virtual const char* name() const = 0;
    virtual void visit(World& w, NamedVisitor& v) = 0;
    virtual void erase(std::uint32_t entityIndex) = 0;
  };
  template <class T>
  struct Store final : StoreBase {
    std::vector<T> dense;
    std::vector<Entity> owners;
    std::vector<std::uint32_t> sparse;
    const char* name() const override { return T::kName; }
    void visit(World& w, NamedVisitor& v) override {
      if constexpr (HasFields<T>) {
        for (std::size_t i = 0; i < dense.size(); ++i) {
          v.begin(w.name(owners[i]) + "/" + T::kName + "/");
          dense[i].visitFields(v.fields());
        }
      }
    }
    void erase(std::uint32_t entityIndex) override {
      if (entityIndex >= sparse.size() || sparse[entityIndex] == kNone) return;
      const std::uint32_t slot = sparse[entityIndex];
      const std::uint32_t last = static_cast<std::uint32_t>(dense.size() - 1);
      if (slot != last) {
        dense[slot] = std::move(dense[last]);
        owners[slot] = owners[last];
        sparse[owners[slot].index] = slot;
      }
      dense.pop_back();
      owners.pop_back();
      sparse[entityIndex] = kNone;
    }
  };

  template <class T>
  Store<T>& store() {
    const ComponentId id = componentId<T>();
    if (stores_.size() <= std::size_t(id)) stores_.resize(id + 1);
    if (!stores_[id]) stores_[id] = std::make_unique<Store<T>>();
    return static_cast<Store<T>&>(*stores_[id]);
  }
  template <class V>
  static std::vector<V>& emptyVector() {
    static std::vector<V> none;
    return none;
  }
  template <class T>
  Store<T>* findStore() {
    const ComponentId id = componentId<T>();
    if (stores_.size() <= std::size_t(id) || !stores_[id]) return nullptr;
    return static_cast<Store<T>*>(stores_[id].get());
  }
  void checkAlive(Entity e) const {
    if (!alive(e)) throw std::logic_error("stale or invalid entity handle");
  }

  std::vector<std::uint32_t> generations_;
  std::vector<bool> live_;
  std::vector<std::string> names_;
  std::vector<std::uint32_t> freeSlots_;
  std::vector<std::unique_ptr<StoreBase>> stores_;
};

}  // namespace mb

#pragma once
/// \file
/// One way to walk the arrays inside a component. The same visit serves the state hash, the
/// checkpoint, resume and the non-finite check, so a new array is added in one place only.
#include <string_view>
#include <vector>
#include <cstdint>

#include "engine/grid/array3.h"
#include "engine/grid/grid.h"

namespace mb {

/// State arrays define the simulation (checkpointed and hashed); Transient arrays are rebuilt every
/// substep (only checked for non-finite values).
enum class FieldRole : std::uint8_t { State, Transient };

/// Receives each array of a component. Names are stable: they are the checkpoint dataset names.
/// Grids keep their shape across a load (the scene fixes it); `values` arrays may change length during a
/// run (particles, meshes) and take the stored length on load.
struct FieldVisitor {
  virtual ~FieldVisitor() = default;
  virtual void grid(std::string_view name, Array3f& a, FieldRole role) = 0;
  virtual void grid(std::string_view name, Array3u8& a, FieldRole role) = 0;
  virtual void values(std::string_view name, std::vector<float>& a, FieldRole role) = 0;
  virtual void values(std::string_view name, std::vector<double>& a, FieldRole role) = 0;
  virtual void values(std::string_view name, std::vector<std::int64_t>& a, FieldRole role) = 0;
  virtual void values(std::string_view name, std::vector<std::uint8_t>& a, FieldRole role) = 0;
  virtual void values(std::string_view name, std::vector<std::int8_t>& a, FieldRole role) = 0;
  /// Arrays of 3-vectors: particle positions and velocities (State), mesh node positions and surface
  /// vertices (Transient, rebuilt from State arrays). A State one is checkpointed and hashed as 3N floats
  /// (x0 y0 z0 x1 ...) and takes the stored length on load, as `values` do; hosts that read the arrays
  /// (the Python module's numpy views) see them as (N, 3). The default ignores them, for visitors that
  /// need only the other arrays.
  virtual void points(std::string_view, std::vector<Vec3f>&, FieldRole) {}
};

}  // namespace mb

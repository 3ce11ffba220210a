#pragma once
/// \file
/// Diagnostics of the last pressure projection, read by the stepper for stats.jsonl.
namespace mb {

struct SolverStats {
  static constexpr const char* kName = "SolverStats";
  int iterations = 0;
  double relativeResidual = 0;
  double maxDivergence = 0;   ///< 1/s, max over fluid cells of |div u - source| after projection
  double seconds = 0;
  /// The two-way coupling solve of the substep (systems/coupling.cpp), -1 when the scene has none.
  int couplingIterations = -1;
  double couplingResidual = 0;
  /// Solves of the substep that stopped at max_iterations with their true relative residual above the
  /// tolerance (the solver knew, and nobody was told), and the largest such residual: `projection` sets
  /// the first pair for its own solve and the liquid's air-band solve, `coupling_pressure` the second.
  int unconverged = 0;
  double unconvergedResidual = 0;
  int couplingUnconverged = 0;
  double couplingUnconvergedResidual = 0;
};

}  // namespace mb

#pragma once
/// \file
/// A bake: runs a scene frame by frame and writes what DESIGN.md part 3 promises (scene.json, frames,
/// checkpoints, stats.jsonl, last_frame), every file atomically, and resumes from the last committed
/// frame. The `meltburn run` command is a thin shell around this; hosts can call it too.
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>

#include "engine/core/simulation.h"
#include "engine/scene/scene_def.h"

namespace mb {

struct RunOptions {
  std::filesystem::path outDir = "out";
  int frames = -1;            ///< overrides the scene's frame count when > 0
  int threads = 0;            ///< 0 = all cores
  bool resume = false;        ///< continue from DIR/last_frame (from the beginning when no frame is committed)
  bool quiet = false;         ///< no progress on the stream
  /// Run even when the scene's estimated peak memory (estimateMemory) exceeds what the machine can give
  /// (machineMemory, engine/run/machine_memory.h); without it such a scene is refused before it starts.
  bool force = false;
  std::size_t memoryLimit = 0;  ///< bytes the bake may use; 0 = machineMemory()
};

struct RunResult {
  int firstFrame = 0;         ///< first frame computed by this call
  int lastFrame = 0;          ///< last frame committed
  std::uint64_t lastHash = 0;
};

/// Runs the bake. Throws SceneError for a bad scene, a resume that does not fit the directory or a scene
/// that does not fit in memory (nothing is written then), SystemError when a system fails while running
/// (the last committed frame stays intact), IoError when a file cannot be written (naming it; the last
/// committed frame stays intact) or when no checkpoint to resume from reads back. Progress goes to
/// `progress` unless quiet; notes about what a resume does and warnings (unconverged pressure solves, once
/// per frame) go there even when quiet.
///
/// Resume: from the newest checkpoint at or before DIR/last_frame that reads back (readCheckpoint checks
/// its state hash); a corrupt or truncated newer one is skipped, with a note, and its frames run again.
RunResult runBake(const SceneDef& scene, const RunOptions& options, std::ostream& progress);

/// The frame's line of stats.jsonl (README.md, "What a run writes"), without the newline; the Python
/// module returns the same object from step_frame.
std::string statsLine(const SceneDef& scene, const FrameReport& report, int threads);

/// The file name of frame `frame` of `stem` with extension `ext`: "fluid.0007.vdb".
std::string frameFileName(const std::string& stem, int frame, const std::string& ext);

}  // namespace mb

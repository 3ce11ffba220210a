#pragma once
/// \file
/// The preview of a bake (issue 14): one PNG per frame rendered from the files the run wrote (so it
/// works on any bake, old or new), a labelled contact sheet, and a movie where ffmpeg is installed.
/// Smoke and fire are volume-rendered from the frame's VDB (density absorbs, hot gas glows as a
/// blackbody, the blue core glows blue), the liquid's `surface` level set and the solids' PLY surfaces
/// are ray traced with simple shading, the spray is drawn as small spheres.
#include <filesystem>
#include <iosfwd>
#include <map>
#include <string>
#include <vector>

#include "engine/render/camera.h"
#include "engine/render/image.h"
#include "engine/render/volume_look.h"

namespace mb {

/// The files of one frame in DIR/frames (DESIGN.md part 3); any of them may be missing.
struct FrameFiles {
  int frame = 0;
  std::filesystem::path vdb;                  ///< fluid.NNNN.vdb, empty when absent
  std::vector<std::filesystem::path> meshes;  ///< every other STEM.NNNN.ply (solids, shells), by name
  std::filesystem::path spray;                ///< particles.NNNN.ply, empty when absent
};

/// Every frame number that has a file in `framesDir`, ascending.
std::vector<int> bakedFrames(const std::filesystem::path& framesDir);
/// The files of `frame` in `framesDir`.
FrameFiles frameFiles(const std::filesystem::path& framesDir, int frame);

struct PreviewLook {
  VolumeLook volume;
  Vec3d lightDirection = Vec3d(0.35, 0.85, 0.4);  ///< toward the light, world (normalized on use)
  Vec3d liquidColor = Vec3d(0.18, 0.42, 0.78);
  Vec3d solidColor = Vec3d(0.86, 0.88, 0.9);      ///< at or below coldTemperature
  Vec3d hotColor = Vec3d(0.95, 0.38, 0.12);       ///< at or above hotTemperature
  double coldTemperature = 273.15, hotTemperature = 700.0;  ///< K, the tint's range
  double burntDarkening = 0.85;                   ///< fraction of the colour a fully reacted sheet (Y = Ymax) loses
  /// Y of full combustion per mesh name (a burning shell's combustion.y_max); 1 for the others.
  std::map<std::string, double> fullReaction;
  Vec3d skyTop = Vec3d(0.07, 0.08, 0.1), skyBottom = Vec3d(0.02, 0.022, 0.026);  ///< dark, so smoke shows
  /// The fluid domain's box: its floor (y = its lowest face) is drawn as a grey plane for orientation,
  /// and liquid that reaches its walls is closed by them. None when lo > hi.
  Vec3d domainLo = Vec3d::Constant(1), domainHi = Vec3d::Constant(-1);
  Vec3d floorColor = Vec3d(0.32, 0.32, 0.33);
};

/// Renders one frame into `out` (resized to the camera's size), in parallel over rows in the calling
/// task arena. Every pixel depends only on its own ray, so the bytes are the same at any thread count.
/// Throws IoError for a file that cannot be read.
void renderPreviewFrame(const FrameFiles& files, const PinholeCamera& camera, const PreviewLook& look, RgbImage& out);

/// A grid of frames shrunk to `tileWidth` pixels across (area average), each labelled with its frame
/// number, at most `columns` to a row.
RgbImage contactSheet(const std::vector<std::pair<int, const RgbImage*>>& frames, int tileWidth, int columns);

struct PreviewOptions {
  int first = 1, last = -1;     ///< frames to render (last -1: through the bake's last)
  int width = 640, height = 360;
  int sheetEvery = 0;           ///< every Nth frame on the contact sheet; 0: enough for at most 24 tiles
  bool movie = true;            ///< OUTDIR/preview/movie.mp4 when ffmpeg is on PATH
};

struct PreviewResult {
  std::vector<int> frames;      ///< rendered, ascending
  double secondsPerFrame = 0;   ///< rendering alone (reading the files included, writing not)
  std::filesystem::path sheet, movie;  ///< movie empty when not made
};

/// Renders OUTDIR/preview/NNNN.png for the bake in outDir (its scene.json gives the camera, or the
/// default one, and the domain), then sheet.png and, where ffmpeg exists, movie.mp4. Progress and the
/// reason for a skipped movie go to `log`. Throws IoError (missing scene.json, no frames in range,
/// unreadable files) and SceneError (a scene.json that does not load).
PreviewResult writePreview(const std::filesystem::path& outDir, const PreviewOptions& options, std::ostream& log);

/// The camera and look writePreview uses for a bake of that scene at that size.
struct SceneDef;
PinholeCamera previewCameraFor(const SceneDef& scene, int width, int height);
PreviewLook previewLookFor(const SceneDef& scene);

}  // namespace mb

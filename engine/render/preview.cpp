#include "engine/render/preview.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <map>
#include <ostream>
#include <set>
#include <sstream>
#include <optional>
#include <cstdio>

#include <unistd.h>

#include "engine/core/parallel.h"
#include "engine/io/atomic_file.h"
#include "engine/io/ply_io.h"
#include "engine/io/png_io.h"
#include "engine/io/vdb_render.h"
#include "engine/render/font.h"
#include "engine/render/surface_scene.h"
#include "engine/scene/scene_json.h"

namespace mb {
namespace fs = std::filesystem;

namespace {

// "stem.NNNN.ext" -> (stem, NNNN); false for other names (temporaries start with '.').
bool parseFrameName(const std::string& name, std::string& stem, int& frame, std::string& ext) {
  if (name.empty() || name[0] == '.') return false;
  const std::size_t e = name.rfind('.');
  if (e == std::string::npos || e < 6) return false;
  const std::size_t n = name.rfind('.', e - 1);
  if (n == std::string::npos || e - n != 5) return false;
  for (std::size_t i = n + 1; i < e; ++i)
    if (name[i] < '0' || name[i] > '9') return false;
  stem = name.substr(0, n);
  frame = std::stoi(name.substr(n + 1, 4));
  ext = name.substr(e + 1);
  return !stem.empty();
}

const std::vector<float>* property(const PlyMesh& m, const char* name) {
  for (const auto& [n, v] : m.vertexProps)
    if (n == name) return &v;
  return nullptr;
}

std::uint8_t toByte(double linear) {
  // sRGB-like display gamma; clamp first so hot gas saturates to white instead of wrapping.
  const double c = std::clamp(linear, 0.0, 1.0);
  return std::uint8_t(std::lround(255.0 * std::pow(c, 1.0 / 2.2)));
}

// The floor: y = lo.y within [lo.x, hi.x] x [lo.z, hi.z], seen from above only.
bool floorHit(const PreviewLook& look, const Vec3d& o, const Vec3d& d, double& t) {
  if (look.domainLo.x() > look.domainHi.x() || !(d.y() < 0) || !(o.y() > look.domainLo.y())) return false;
  t = (look.domainLo.y() - o.y()) / d.y();
  const Vec3d p = o + t * d;
  return p.x() >= look.domainLo.x() && p.x() <= look.domainHi.x() && p.z() >= look.domainLo.z() && p.z() <= look.domainHi.z();
}

}  // namespace

std::vector<int> bakedFrames(const fs::path& framesDir) {
  std::set<int> frames;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(framesDir, ec)) {
    std::string stem, ext;
    int f = 0;
    if (parseFrameName(e.path().filename().string(), stem, f, ext) && (ext == "vdb" || ext == "ply")) frames.insert(f);
  }
  if (ec) throw IoError(framesDir, "cannot list the frames: " + ec.message());
  return {frames.begin(), frames.end()};
}

FrameFiles frameFiles(const fs::path& framesDir, int frame) {
  FrameFiles f;
  f.frame = frame;
  std::error_code ec;
  std::map<std::string, fs::path> meshes;  // sorted by name: the scene is built in the same order every time
  for (const auto& e : fs::directory_iterator(framesDir, ec)) {
    std::string stem, ext;
    int n = 0;
    if (!parseFrameName(e.path().filename().string(), stem, n, ext) || n != frame) continue;
    if (ext == "vdb" && stem == "fluid") f.vdb = e.path();
    else if (ext == "ply" && stem == "particles") f.spray = e.path();
    else if (ext == "ply") meshes[stem] = e.path();
  }
  if (ec) throw IoError(framesDir, "cannot list the frames: " + ec.message());
  for (auto& [name, p] : meshes) f.meshes.push_back(p);
  return f;
}

void renderPreviewFrame(const FrameFiles& files, const PinholeCamera& camera, const PreviewLook& look, RgbImage& out) {
  std::unique_ptr<VdbFrameGrids> grids;
  if (!files.vdb.empty()) {
    grids = std::make_unique<VdbFrameGrids>(files.vdb);
    if (look.domainLo.x() <= look.domainHi.x()) grids->setDomain(look.domainLo, look.domainHi);
  }
  SurfaceScene surfaces;
  for (const fs::path& p : files.meshes) {
    PlyMesh m = readPly(p);
    std::vector<float> temperature, reaction;
    if (const auto* t = property(m, "temperature")) temperature = *t;
    if (const auto* r = property(m, "reaction")) reaction = *r;
    // The shading darkens by the reaction's progress, Y / Ymax.
    std::string stem, ext;
    int n = 0;
    if (parseFrameName(p.filename().string(), stem, n, ext))
      if (const auto it = look.fullReaction.find(stem); it != look.fullReaction.end() && it->second > 0)
        for (float& y : reaction) y = float(y / it->second);
    surfaces.addMesh(m.vertices, m.faces, std::move(temperature), std::move(reaction));
  }
  if (!files.spray.empty()) {
    PlyMesh s = readPly(files.spray);
    const std::vector<float>* radius = property(s, "radius");
    // Without a radius column: a quarter of a fluid cell, about a droplet of the particle level set.
    const float fallback = grids ? float(0.25 * grids->voxelSize()) : 0.005f;
    surfaces.addSpheres(s.vertices, radius ? *radius : std::vector<float>{fallback});
  }
  surfaces.commit();

  const int W = camera.width(), H = camera.height();
  out.resize(W, H);
  const Vec3d light = look.lightDirection.normalized();
  const Vec3d eye = camera.position();
  const bool drawSurface = grids && grids->hasSurface(), drawVolume = grids && grids->hasVolume();

  const ForkJoinSync sync;  // TBB's fork and join, told to ThreadSanitizer (engine/core/parallel.h)
  tbb::parallel_for(tbb::blocked_range<int>(0, H, 4), [&](const tbb::blocked_range<int>& rows) {
    sync.enter();
    std::optional<VdbRayWorker> rays;
    if (grids) rays.emplace(*grids);
    for (int y = rows.begin(); y != rows.end(); ++y) {
      const double s = double(y) / std::max(H - 1, 1);
      const Vec3d sky = (1 - s) * look.skyTop + s * look.skyBottom;
      for (int x = 0; x < W; ++x) {
        const Vec3d d = camera.direction(x + 0.5, y + 0.5);
        Vec3d color = sky;
        double tOpaque = std::numeric_limits<double>::infinity();
        SurfaceHit sh;
        const bool solidHit = surfaces.intersect(eye, d, tOpaque, sh);
        if (solidHit) tOpaque = sh.t;
        double tl = 0;
        Vec3d nl;
        const bool liquidHit = drawSurface && rays->surfaceHit(eye, d, tOpaque, tl, nl);
        double tf = 0;
        const bool floor = floorHit(look, eye, d, tf) && tf < tOpaque && (!liquidHit || tf < tl);
        const auto lambert = [&](const Vec3d& n, const Vec3d& base) {
          return base * (0.25 + 0.75 * std::max(0.0, n.dot(light)));
        };
        if (liquidHit && !floor) {
          tOpaque = tl;
          if (nl.dot(d) > 0) nl = -nl;
          // Water: diffuse body colour, a Blinn highlight, and more sky toward grazing angles (Schlick).
          const Vec3d half = (light - d).normalized();
          const double spec = std::pow(std::max(0.0, nl.dot(half)), 60.0);
          const double fresnel = 0.04 + 0.96 * std::pow(1.0 - std::max(0.0, -nl.dot(d)), 5.0);
          color = (1 - fresnel) * lambert(nl, look.liquidColor) + fresnel * Vec3d(0.55, 0.6, 0.68) + Vec3d::Constant(0.6 * spec);
        } else if (floor) {
          tOpaque = tf;
          color = look.floorColor * (0.25 + 0.75 * std::max(0.0, light.y()));
        } else if (solidHit) {
          Vec3d base = sh.sphere ? look.liquidColor : look.solidColor;
          if (!sh.sphere && sh.hasTemperature) {
            const double a = std::clamp((sh.temperature - look.coldTemperature) / (look.hotTemperature - look.coldTemperature), 0.0, 1.0);
            base = (1 - a) * look.solidColor + a * look.hotColor;
          }
          if (!sh.sphere && sh.hasReaction) base *= 1.0 - look.burntDarkening * std::clamp(double(sh.reaction), 0.0, 1.0);
          color = lambert(sh.normal, base);
        }
        if (drawVolume) {
          Vec3d radiance = Vec3d::Zero();
          double transmittance = 1;
          rays->march(eye, d, 0.0, tOpaque, look.volume, radiance, transmittance);
          color = radiance + transmittance * color;
        }
        out.set(x, y, {toByte(color.x()), toByte(color.y()), toByte(color.z())});
      }
    }
    sync.leave();
  });
  sync.joined();
}

RgbImage contactSheet(const std::vector<std::pair<int, const RgbImage*>>& frames, int tileWidth, int columns) {
  RgbImage sheet;
  if (frames.empty()) return sheet;
  const RgbImage& first = *frames.front().second;
  const int tw = std::max(1, tileWidth), th = std::max(1, int(std::lround(double(tw) * first.height / first.width)));
  const int cols = std::max(1, std::min(columns, int(frames.size())));
  const int rowsN = (int(frames.size()) + cols - 1) / cols;
  const int gap = 4;
  sheet.resize(cols * (tw + gap) + gap, rowsN * (th + gap) + gap, {24, 24, 26});
  for (std::size_t n = 0; n < frames.size(); ++n) {
    const RgbImage& src = *frames[n].second;
    const int ox = gap + int(n % cols) * (tw + gap), oy = gap + int(n / cols) * (th + gap);
    for (int y = 0; y < th; ++y) {
      const int y0 = y * src.height / th, y1 = std::max(y0 + 1, (y + 1) * src.height / th);
      for (int x = 0; x < tw; ++x) {
        const int x0 = x * src.width / tw, x1 = std::max(x0 + 1, (x + 1) * src.width / tw);
        unsigned r = 0, g = 0, b = 0, c = 0;
        for (int sy = y0; sy < y1; ++sy)
          for (int sx = x0; sx < x1; ++sx) {
            const Rgb8 p = src.at(sx, sy);
            r += p.r; g += p.g; b += p.b; ++c;
          }
        sheet.set(ox + x, oy + y, {std::uint8_t(r / c), std::uint8_t(g / c), std::uint8_t(b / c)});
      }
    }
    // The frame number on a dark plate in the tile's corner.
    const std::string label = std::to_string(frames[n].first);
    const int lw = textWidth(label) + 3, lh = kGlyphHeight + 4;
    for (int y = 0; y < lh; ++y)
      for (int x = 0; x < lw; ++x) sheet.plot(ox + x, oy + y, {0, 0, 0});
    drawText(sheet, ox + 2, oy + 2, label, {255, 255, 255});
  }
  return sheet;
}

PinholeCamera previewCameraFor(const SceneDef& scene, int width, int height) {
  const GridShape g = scene.fluid.shape();
  const CameraDef c = scene.camera ? *scene.camera : previewCamera(g.origin, g.size(), double(width) / height);
  return PinholeCamera(c, width, height);
}

PreviewLook previewLookFor(const SceneDef& scene) {
  PreviewLook look;
  look.volume.ambientTemperature = scene.fluid.ambientTemperature;
  if (scene.fire) look.volume.maxTemperature = scene.fire->maxTemperature;
  look.coldTemperature = std::min(273.15, scene.fluid.ambientTemperature);
  const GridShape g = scene.fluid.shape();
  look.domainLo = g.origin;
  look.domainHi = g.origin + g.size();
  for (const ShellDef& sh : scene.shells)
    if (sh.combustion) look.fullReaction[sh.name] = sh.combustion->yMax;
  return look;
}

namespace {

std::string shellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

bool onPath(const std::string& program) {
  const char* path = std::getenv("PATH");
  if (!path) return false;
  std::stringstream ss(path);
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    std::error_code ec;
    const fs::path p = fs::path(dir.empty() ? "." : dir) / program;
    if (fs::is_regular_file(p, ec) && ::access(p.c_str(), X_OK) == 0) return true;
  }
  return false;
}

}  // namespace

PreviewResult writePreview(const fs::path& outDir, const PreviewOptions& o, std::ostream& log) {
  const fs::path scenePath = outDir / "scene.json";
  if (!fs::exists(scenePath)) throw IoError(scenePath, "missing: not a bake directory (meltburn run writes it)");
  const SceneDef scene = loadScene(scenePath);
  const fs::path framesDir = outDir / "frames";
  std::vector<int> frames;
  for (int f : bakedFrames(framesDir))
    if (f >= o.first && (o.last < 0 || f <= o.last)) frames.push_back(f);
  if (frames.empty())
    throw IoError(framesDir, "no frames in " + std::to_string(o.first) + ":" + (o.last < 0 ? std::string("end") : std::to_string(o.last)));
  const fs::path dir = outDir / "preview";
  fs::create_directories(dir);
  const PinholeCamera camera = previewCameraFor(scene, o.width, o.height);
  const PreviewLook look = previewLookFor(scene);

  const int every = o.sheetEvery > 0 ? o.sheetEvery : std::max(1, int((frames.size() + 23) / 24));
  std::vector<RgbImage> kept;  // the contact sheet's frames, kept at full size until the sheet is made
  std::vector<int> keptFrames;
  RgbImage image;
  PreviewResult result;
  double seconds = 0;
  for (std::size_t n = 0; n < frames.size(); ++n) {
    const auto t0 = std::chrono::steady_clock::now();
    renderPreviewFrame(frameFiles(framesDir, frames[n]), camera, look, image);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    char name[16];
    std::snprintf(name, sizeof name, "%04d.png", frames[n]);
    writePng(dir / name, image);
    if (n % every == 0) {
      kept.push_back(image);
      keptFrames.push_back(frames[n]);
    }
    result.frames.push_back(frames[n]);
    log << "preview " << (n + 1) << "/" << frames.size() << ": " << (dir / name).string() << "\n";
  }
  result.secondsPerFrame = seconds / frames.size();
  std::vector<std::pair<int, const RgbImage*>> tiles;
  for (std::size_t i = 0; i < kept.size(); ++i) tiles.emplace_back(keptFrames[i], &kept[i]);
  result.sheet = dir / "sheet.png";
  writePng(result.sheet, contactSheet(tiles, std::max(80, o.width / 4), 6));
  log << "contact sheet (every " << every << " frame" << (every == 1 ? "" : "s") << "): " << result.sheet.string() << "\n";

  if (o.movie) {
    if (!onPath("ffmpeg")) {
      log << "no movie: ffmpeg is not on PATH (apt-get install ffmpeg)\n";
    } else {
      // ffmpeg reads a numbered run of files: the rendered frames from the first on.
      const fs::path movie = dir / "movie.mp4", tmp = dir / ".movie.tmp.mp4";
      std::ostringstream cmd;
      cmd << "ffmpeg -y -loglevel error -framerate " << scene.fps << " -start_number " << frames.front() << " -i "
          << shellQuote((dir / "%04d.png").string()) << " -frames:v " << frames.size()
          << " -vf 'scale=trunc(iw/2)*2:trunc(ih/2)*2' -pix_fmt yuv420p -f mp4 " << shellQuote(tmp.string());
      if (std::system(cmd.str().c_str()) == 0) {
        fs::rename(tmp, movie);
        result.movie = movie;
        log << "movie: " << movie.string() << "\n";
      } else {
        std::error_code ec;
        fs::remove(tmp, ec);
        log << "no movie: ffmpeg failed (" << cmd.str() << ")\n";
      }
    }
  }
  return result;
}

}  // namespace mb

// OpenVDB lives in this file only: one translation unit with its headers costs 12-18 s to compile
// (ENVIRONMENT.md), and no engine header may expose it.
#include "engine/io/vdb_io.h"

#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/tools/SignedFloodFill.h>
#include <tbb/parallel_for.h>

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <mutex>
#include <ostream>
#include <streambuf>

#include "engine/core/parallel.h"
#include "engine/io/atomic_file.h"

namespace mb {
namespace fs = std::filesystem;

namespace {

void initVdb() {
  static std::once_flag once;
  std::call_once(once, [] { openvdb::initialize(); });
}

/// Voxel (i,j,k) centre at shape.cellCenter(i,j,k): scale by dx, then shift by origin + dx/2, because
/// OpenVDB places voxel centres at integer index coordinates.
openvdb::math::Transform::Ptr frameTransform(const GridShape& s) {
  auto xf = openvdb::math::Transform::createLinearTransform(s.dx);
  const Vec3d c0 = s.cellCenter(0, 0, 0);
  xf->postTranslate(openvdb::Vec3d(c0.x(), c0.y(), c0.z()));
  return xf;
}

/// Builds the tree of `grid` over voxels [0,ex)x[0,ey)x[0,ez) from voxel(i,j,k, leaf, offset), which
/// sets the voxel's value and state in a fresh leaf and returns whether it is active. One 8^3 leaf per
/// task, in parallel; leaves with no active voxel are dropped; the rest are attached serially (the tree
/// is not thread-safe, attaching is cheap). Leaves are disjoint, so the result does not depend on the
/// thread count.
template <class GridT, class VoxelFn>
void buildLeaves(GridT& grid, int ex, int ey, int ez, const VoxelFn& voxel) {
  using LeafT = typename GridT::TreeType::LeafNodeType;
  constexpr int kDim = int(LeafT::DIM);
  const int lx = (ex + kDim - 1) / kDim, ly = (ey + kDim - 1) / kDim, lz = (ez + kDim - 1) / kDim;
  const std::size_t n = std::size_t(lx) * ly * lz;
  std::vector<LeafT*> leaves(n, nullptr);
  const auto bg = grid.background();
  const ForkJoinSync sync;  // TBB's fork and join, told to ThreadSanitizer (engine/core/parallel.h)
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4), [&](const tbb::blocked_range<std::size_t>& r) {
    sync.enter();
    for (std::size_t b = r.begin(); b != r.end(); ++b) {
      const int bx = int(b % lx), by = int((b / lx) % ly), bz = int(b / (std::size_t(lx) * ly));
      const openvdb::Coord o(bx * kDim, by * kDim, bz * kDim);
      auto* leaf = new LeafT(o, bg, false);
      bool any = false;
      for (int dz = 0; dz < kDim; ++dz)
        for (int dy = 0; dy < kDim; ++dy)
          for (int dx = 0; dx < kDim; ++dx) {
            const openvdb::Coord c(o.x() + dx, o.y() + dy, o.z() + dz);
            any |= voxel(c.x(), c.y(), c.z(), *leaf, LeafT::coordToOffset(c));
          }
      if (any) leaves[b] = leaf; else delete leaf;
    }
    sync.leave();
  });
  sync.joined();
  auto& tree = grid.tree();
  for (LeafT* leaf : leaves)
    if (leaf) tree.addLeaf(leaf);
}

openvdb::FloatGrid::Ptr makeScalarGrid(const fs::path& path, const GridShape& s, const VdbScalarView& view) {
  if (!view.data) throw IoError(path, "grid '" + view.name + "': no data");
  const Array3f& a = *view.data;
  if (a.nx != s.nx || a.ny != s.ny || a.nz != s.nz)
    throw IoError(path, "grid '" + view.name + "': array is " + std::to_string(a.nx) + "x" + std::to_string(a.ny) +
                            "x" + std::to_string(a.nz) + ", the shape " + std::to_string(s.nx) + "x" +
                            std::to_string(s.ny) + "x" + std::to_string(s.nz));
  const int nx = s.nx, ny = s.ny, nz = s.nz;
  openvdb::FloatGrid::Ptr grid;
  if (view.levelSet) {
    const float band = view.background;
    if (!(band > 0)) throw IoError(path, "grid '" + view.name + "': a level set needs a band width > 0");
    grid = openvdb::FloatGrid::create(band);
    grid->setGridClass(openvdb::GRID_LEVEL_SET);
    // Narrow band: |phi| < band is active with its value; anything else is inactive at +-band with the
    // sign of phi (voxels past the domain edge take the sign of the nearest cell), which is the state
    // OpenVDB's level-set tools expect.
    buildLeaves(*grid, nx, ny, nz, [&](int i, int j, int k, auto& leaf, openvdb::Index off) {
      const bool inside = i < nx && j < ny && k < nz;
      const float phi = a(std::min(i, nx - 1), std::min(j, ny - 1), std::min(k, nz - 1));
      if (inside && std::fabs(phi) < band) {
        leaf.setValueOn(off, phi);
        return true;
      }
      leaf.setValueOff(off, std::copysign(band, phi));
      return false;
    });
    // Inside tiles (and any inactive voxel whose sign the clamp got wrong) become -band; OpenVDB
    // derives the signs from the active voxels around them.
    openvdb::tools::signedFloodFill(grid->tree());
  } else {
    const float bg = view.background, tol = view.tolerance;
    grid = openvdb::FloatGrid::create(bg);
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);
    buildLeaves(*grid, nx, ny, nz, [&](int i, int j, int k, auto& leaf, openvdb::Index off) {
      if (i >= nx || j >= ny || k >= nz) return false;
      const float val = a(i, j, k);
      if (!(std::fabs(val - bg) <= tol)) {  // NaN stays active: a bad value should be seen, not hidden
        leaf.setValueOn(off, val);
        return true;
      }
      return false;  // inactive at the background the leaf was filled with
    });
  }
  grid->setName(view.name);
  grid->setTransform(frameTransform(s));
  return grid;
}

openvdb::Vec3SGrid::Ptr makeVectorGrid(const fs::path& path, const GridShape& s, const VdbVectorView& view) {
  if (!view.u || !view.v || !view.w) throw IoError(path, "grid '" + view.name + "': missing a face array");
  const Array3f &u = *view.u, &v = *view.v, &w = *view.w;
  const int nx = s.nx, ny = s.ny, nz = s.nz;
  if (u.nx != nx + 1 || u.ny != ny || u.nz != nz || v.nx != nx || v.ny != ny + 1 || v.nz != nz || w.nx != nx ||
      w.ny != ny || w.nz != nz + 1)
    throw IoError(path, "grid '" + view.name + "': face arrays must be (nx+1,ny,nz), (nx,ny+1,nz), (nx,ny,nz+1)");
  auto grid = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
  const float tol = view.tolerance;
  // Voxel (i,j,k) holds the velocities on the lower x, y, z faces of cell (i,j,k); voxels up to
  // (nx,ny,nz) keep the upper boundary faces, where the components that do not exist are zero.
  buildLeaves(*grid, nx + 1, ny + 1, nz + 1, [&](int i, int j, int k, auto& leaf, openvdb::Index off) {
    if (i > nx || j > ny || k > nz) return false;
    const float cu = (j < ny && k < nz) ? u(i, j, k) : 0.0f;
    const float cv = (i < nx && k < nz) ? v(i, j, k) : 0.0f;
    const float cw = (i < nx && j < ny) ? w(i, j, k) : 0.0f;
    if (std::fabs(cu) <= tol && std::fabs(cv) <= tol && std::fabs(cw) <= tol) return false;
    leaf.setValueOn(off, openvdb::Vec3s(cu, cv, cw));
    return true;
  });
  grid->setName(view.name);
  grid->setGridClass(openvdb::GRID_STAGGERED);
  grid->setVectorType(openvdb::VEC_CONTRAVARIANT_RELATIVE);
  grid->setTransform(frameTransform(s));
  return grid;
}

/// An output buffer over a file descriptor that remembers the first failed system call. OpenVDB's
/// File::write streams into a std::ofstream and never looks at it afterwards, so a full disk or a file-size
/// limit (ENOSPC, EFBIG) left a truncated .vdb that was then renamed into place as a finished frame; an
/// ofstream would only set badbit, and errno may no longer be the write's by the time anyone asks.
/// Seeking flushes and moves the descriptor: the seekable archive goes back to patch grid offsets.
class FdOutBuf final : public std::streambuf {
 public:
  explicit FdOutBuf(int fd) : fd_(fd), buf_(std::size_t(1) << 16) { resetPut(); }
  int error() const { return error_; }   ///< errno of the first failed call, 0 when all succeeded
  bool flushAll() { return flushBuffer(); }

 protected:
  int_type overflow(int_type c) override {
    if (!flushBuffer()) return traits_type::eof();
    if (!traits_type::eq_int_type(c, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(c);
      pbump(1);
    }
    return traits_type::not_eof(c);
  }
  std::streamsize xsputn(const char* s, std::streamsize n) override {
    // Large blocks (compressed leaf buffers) go straight to the descriptor instead of through the buffer.
    if (n < std::streamsize(buf_.size()) / 2) return std::streambuf::xsputn(s, n);
    if (!flushBuffer() || !writeAll(s, std::size_t(n))) return 0;
    return n;
  }
  int sync() override { return flushBuffer() ? 0 : -1; }
  pos_type seekoff(off_type off, std::ios_base::seekdir dir, std::ios_base::openmode) override {
    if (!flushBuffer()) return pos_type(off_type(-1));
    const int whence = dir == std::ios_base::beg ? SEEK_SET : dir == std::ios_base::cur ? SEEK_CUR : SEEK_END;
    const off_t at = ::lseek(fd_, off_t(off), whence);
    if (at < 0) {
      record(errno);
      return pos_type(off_type(-1));
    }
    return pos_type(off_type(at));
  }
  pos_type seekpos(pos_type pos, std::ios_base::openmode which) override {
    return seekoff(off_type(pos), std::ios_base::beg, which);
  }

 private:
  void resetPut() { setp(buf_.data(), buf_.data() + buf_.size()); }
  void record(int e) { if (error_ == 0) error_ = e != 0 ? e : EIO; }
  bool writeAll(const char* p, std::size_t n) {
    while (n > 0) {
      const ssize_t k = ::write(fd_, p, n);
      if (k < 0) {
        if (errno == EINTR) continue;
        record(errno);
        return false;
      }
      p += k;
      n -= std::size_t(k);
    }
    return true;
  }
  bool flushBuffer() {
    if (error_ != 0) return false;  // once a write failed, the file is short: write nothing more
    const std::size_t n = std::size_t(pptr() - pbase());
    const bool ok = writeAll(pbase(), n);
    resetPut();
    return ok;
  }

  int fd_;
  std::vector<char> buf_;
  int error_ = 0;
};

/// File::write's archive, onto a stream of ours (Archive::write with seekable = true is what File::write
/// calls on its own ofstream, so the bytes are the same).
class StreamArchive final : public openvdb::io::Archive {
 public:
  void writeTo(std::ostream& os, const openvdb::GridPtrVec& grids, const openvdb::MetaMap& meta) const {
    Archive::write(os, grids, /*seekable=*/true, meta);
  }
};

/// Writes `grids` to the new file `tmp`, checking every write, the flush and the close: a failure throws
/// IoError naming `path` (the frame's final name, the one the user knows) and the system's cause.
void writeGridsChecked(const fs::path& path, const fs::path& tmp, const openvdb::GridPtrVec& grids,
                       const openvdb::MetaMap& meta, std::uint32_t compression) {
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw IoError(path, "create " + tmp.string() + " failed: " + std::strerror(errno));
  FdOutBuf buf(fd);
  std::ostream os(&buf);
  StreamArchive archive;
  archive.setCompression(compression);
  const auto writeFailed = [&] {
    return IoError(path, "write " + tmp.string() + " failed: " + std::strerror(buf.error() != 0 ? buf.error() : EIO));
  };
  try {
    archive.writeTo(os, grids, meta);
  } catch (...) {
    ::close(fd);
    if (buf.error() != 0) throw writeFailed();  // the stream failed first; OpenVDB's complaint is a symptom
    throw;
  }
  if (!buf.flushAll() || buf.error() != 0 || !os) {
    ::close(fd);
    throw writeFailed();
  }
  if (::close(fd) != 0) throw IoError(path, "close " + tmp.string() + " failed: " + std::strerror(errno));
}

/// Opens a VDB file for reading; the caller catches openvdb exceptions.
openvdb::GridPtrVecPtr readAllGrids(const fs::path& path, openvdb::MetaMap::Ptr* meta = nullptr) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw IoError(path, "no such file");
  initVdb();
  openvdb::io::File file(path.string());
  file.open();
  auto grids = file.getGrids();
  if (meta) *meta = file.getMetadata();
  file.close();
  return grids;
}

template <class Fn>
auto translateErrors(const fs::path& path, const Fn& fn) {
  try {
    return serialUnderTsan(fn);  // OpenVDB's own loops: see engine/core/parallel.h
  } catch (const IoError&) {
    throw;
  } catch (const std::exception& e) {  // openvdb::Exception and std::bad_alloc among them
    throw IoError(path, std::string("OpenVDB: ") + e.what());
  }
}

}  // namespace

void writeVdbFrame(const fs::path& path, const GridShape& shape, const std::vector<VdbScalarView>& scalars,
                   const std::vector<VdbVectorView>& vectors, const std::map<std::string, double>& meta) {
  translateErrors(path, [&] {
    initVdb();
    openvdb::GridPtrVec grids;
    for (const auto& s : scalars) grids.push_back(makeScalarGrid(path, shape, s));
    for (const auto& v : vectors) grids.push_back(makeVectorGrid(path, shape, v));
    openvdb::MetaMap fileMeta;
    for (const auto& [key, value] : meta) fileMeta.insertMeta(key, openvdb::DoubleMetadata(value));
    commitAtomic(path, [&](const fs::path& tmp) {
      // Blosc (lz4) is fast enough not to dominate a frame; the active-mask flag stores only active
      // values plus the inactive ones that differ from the background.
      std::uint32_t comp = openvdb::io::COMPRESS_ACTIVE_MASK;
      comp |= openvdb::io::Archive::hasBloscCompression() ? openvdb::io::COMPRESS_BLOSC : openvdb::io::COMPRESS_ZIP;
      writeGridsChecked(path, tmp, grids, fileMeta, comp);
    });
    return 0;
  });
}

VdbFileInfo readVdbInfo(const fs::path& path) {
  return translateErrors(path, [&] {
    openvdb::MetaMap::Ptr meta;
    auto grids = readAllGrids(path, &meta);
    VdbFileInfo info;
    for (const auto& g : *grids) {
      VdbGridInfo gi;
      gi.name = g->getName();
      gi.valueType = g->valueType();
      gi.gridClass = openvdb::GridBase::gridClassToString(g->getGridClass());
      if (g->isType<openvdb::Vec3SGrid>() || g->isType<openvdb::Vec3DGrid>() || g->isType<openvdb::Vec3IGrid>())
        gi.vectorType = openvdb::GridBase::vecTypeToString(g->getVectorType());
      const auto& xf = g->transform();
      gi.voxelSize = xf.voxelSize().x();
      const auto p0 = xf.indexToWorld(openvdb::Vec3d(0, 0, 0));
      gi.voxel0World = Vec3d(p0.x(), p0.y(), p0.z());
      gi.linearTransform = xf.isLinear();
      gi.uniformScale = xf.hasUniformScale();
      gi.activeVoxels = std::size_t(g->activeVoxelCount());
      if (auto f = openvdb::gridConstPtrCast<openvdb::FloatGrid>(g)) gi.background = f->background();
      if (auto vg = openvdb::gridConstPtrCast<openvdb::Vec3SGrid>(g)) gi.background = vg->background().x();
      info.grids.push_back(std::move(gi));
    }
    if (meta) {
      for (auto it = meta->beginMeta(); it != meta->endMeta(); ++it) {
        if (auto d = openvdb::DynamicPtrCast<openvdb::DoubleMetadata>(it->second)) info.meta[it->first] = d->value();
        else if (auto f = openvdb::DynamicPtrCast<openvdb::FloatMetadata>(it->second)) info.meta[it->first] = f->value();
        else if (auto i = openvdb::DynamicPtrCast<openvdb::Int32Metadata>(it->second)) info.meta[it->first] = i->value();
        else if (auto l = openvdb::DynamicPtrCast<openvdb::Int64Metadata>(it->second)) info.meta[it->first] = double(l->value());
      }
    }
    return info;
  });
}

std::vector<VdbScalarGrid> readVdbScalars(const fs::path& path, const GridShape& shape) {
  return translateErrors(path, [&] {
    auto grids = readAllGrids(path);
    std::vector<VdbScalarGrid> out;
    const openvdb::CoordBBox box(openvdb::Coord(0), openvdb::Coord(shape.nx - 1, shape.ny - 1, shape.nz - 1));
    for (const auto& g : *grids) {
      auto f = openvdb::gridConstPtrCast<openvdb::FloatGrid>(g);
      if (!f) continue;
      VdbScalarGrid r;
      r.name = f->getName();
      r.levelSet = f->getGridClass() == openvdb::GRID_LEVEL_SET;
      r.background = f->background();
      r.data.resize(shape.nx, shape.ny, shape.nz);
      r.active.resize(shape.nx, shape.ny, shape.nz);
      auto acc = f->getConstAccessor();
      for (int k = 0; k < shape.nz; ++k)
        for (int j = 0; j < shape.ny; ++j)
          for (int i = 0; i < shape.nx; ++i) {
            const openvdb::Coord c(i, j, k);
            r.data(i, j, k) = acc.getValue(c);
            r.active(i, j, k) = acc.isValueOn(c) ? 1 : 0;
          }
      for (auto it = f->cbeginValueOn(); it; ++it) {
        if (it.isVoxelValue()) {
          if (!box.isInside(it.getCoord())) ++r.activeOutside;
        } else {
          openvdb::CoordBBox tile;
          it.getBoundingBox(tile);
          openvdb::CoordBBox inter = tile;
          inter.intersect(box);
          r.activeOutside += std::size_t(tile.volume() - (inter.empty() ? 0 : inter.volume()));
        }
      }
      out.push_back(std::move(r));
    }
    return out;
  });
}

std::vector<VdbVectorGrid> readVdbVectors(const fs::path& path, const GridShape& shape) {
  return translateErrors(path, [&] {
    auto grids = readAllGrids(path);
    std::vector<VdbVectorGrid> out;
    const int nx = shape.nx, ny = shape.ny, nz = shape.nz;
    for (const auto& g : *grids) {
      auto vg = openvdb::gridConstPtrCast<openvdb::Vec3SGrid>(g);
      if (!vg) continue;
      VdbVectorGrid r;
      r.name = vg->getName();
      r.staggered = vg->getGridClass() == openvdb::GRID_STAGGERED;
      r.u.resize(nx + 1, ny, nz);
      r.v.resize(nx, ny + 1, nz);
      r.w.resize(nx, ny, nz + 1);
      r.active.resize(nx + 1, ny + 1, nz + 1);
      auto acc = vg->getConstAccessor();
      for (int k = 0; k <= nz; ++k)
        for (int j = 0; j <= ny; ++j)
          for (int i = 0; i <= nx; ++i) {
            const openvdb::Coord c(i, j, k);
            const openvdb::Vec3s val = acc.getValue(c);
            r.active(i, j, k) = acc.isValueOn(c) ? 1 : 0;
            if (j < ny && k < nz) r.u(i, j, k) = val.x();
            if (i < nx && k < nz) r.v(i, j, k) = val.y();
            if (i < nx && j < ny) r.w(i, j, k) = val.z();
          }
      out.push_back(std::move(r));
    }
    return out;
  });
}

}  // namespace mb

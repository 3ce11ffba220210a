// I/O layer throughput at the sizes a run produces: a 128^3 state (hash, HDF5 checkpoint), a 128^3 frame of
// five grids (OpenVDB) and a mesh shape's level set. Files go to the system temp directory and include the
// fsync.
#include <benchmark/benchmark.h>
#include <tbb/global_control.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <random>

#include "engine/io/checkpoint.h"
#include "engine/io/mesh_to_levelset.h"
#include "engine/io/ply_io.h"
#include "engine/io/state_archive.h"
#include "engine/io/vdb_io.h"

namespace fs = std::filesystem;

namespace {

constexpr int kN = 128;

fs::path benchDir() {
  static const fs::path d = [] {
    fs::path p = fs::temp_directory_path() / ("mb_io_bench_" + std::to_string(::getpid()));
    fs::create_directories(p);
    return p;
  }();
  return d;
}

/// Ten float fields of 128^3 plus a little of everything else: about 84 MB, the size of a smoke state.
const mb::StateArchive& state128() {
  static const mb::StateArchive s = [] {
    mb::StateArchive a;
    const std::size_t n = std::size_t(kN) * kN * kN;
    std::mt19937 rng(1);
    std::uniform_real_distribution<float> uf(-1, 1);
    const char* names[] = {"fluid/u", "fluid/v", "fluid/w", "fluid/pressure", "fluid/density", "fluid/temperature",
                           "fluid/fuel", "fluid/phi", "fluid/u_tmp", "fluid/divergence"};
    for (const char* name : names) {
      auto& v = a.f32[name];
      v.resize(n);
      for (float& x : v) x = uf(rng);
    }
    a.u8["fluid/kind"].assign(n, 0);
    a.i64["fluid/shape"] = {kN, kN, kN};
    a.f64["time"] = {1.5};
    a.text["scene"] = std::string(4000, 'j');
    return a;
  }();
  return s;
}

void BM_HashState128(benchmark::State& st) {
  tbb::global_control threads(tbb::global_control::max_allowed_parallelism, std::size_t(st.range(0)));
  const auto& s = state128();
  for (auto _ : st) benchmark::DoNotOptimize(s.hash());
  st.SetBytesProcessed(std::int64_t(st.iterations()) * std::int64_t(s.byteSize()));
}
BENCHMARK(BM_HashState128)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_HashBytesSerial(benchmark::State& st) {
  const auto& v = state128().f32.at("fluid/u");
  for (auto _ : st) benchmark::DoNotOptimize(mb::hashBytes(v.data(), v.size() * 4));
  st.SetBytesProcessed(std::int64_t(st.iterations()) * std::int64_t(v.size() * 4));
}
BENCHMARK(BM_HashBytesSerial)->Unit(benchmark::kMillisecond);

void BM_WriteCheckpoint128(benchmark::State& st) {
  const auto& s = state128();
  mb::CheckpointOptions opt;
  opt.compress = st.range(0) != 0;
  for (auto _ : st) mb::writeCheckpoint(benchDir() / "state.h5", s, opt);
  st.SetBytesProcessed(std::int64_t(st.iterations()) * std::int64_t(s.byteSize()));
}
BENCHMARK(BM_WriteCheckpoint128)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

void BM_ReadCheckpoint128(benchmark::State& st) {
  mb::writeCheckpoint(benchDir() / "state_r.h5", state128());
  for (auto _ : st) benchmark::DoNotOptimize(mb::readCheckpoint(benchDir() / "state_r.h5").entryCount());
  st.SetBytesProcessed(std::int64_t(st.iterations()) * std::int64_t(state128().byteSize()));
}
BENCHMARK(BM_ReadCheckpoint128)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

/// A smoke-and-liquid frame: a puff filling ~1/4 of the box, a sphere level set, a swirl velocity.
struct Frame {
  mb::GridShape shape;
  mb::Array3f density, temperature, fuel, surface, u, v, w;
};
const Frame& frame128() {
  static const Frame f = [] {
    Frame fr;
    fr.shape.nx = fr.shape.ny = fr.shape.nz = kN;
    fr.shape.dx = 1.0 / kN;
    for (auto* a : {&fr.density, &fr.temperature, &fr.fuel, &fr.surface}) a->resize(kN, kN, kN);
    fr.u.resize(kN + 1, kN, kN);
    fr.v.resize(kN, kN + 1, kN);
    fr.w.resize(kN, kN, kN + 1);
    const mb::Vec3d c(0.5, 0.4, 0.5);
    for (int k = 0; k < kN; ++k)
      for (int j = 0; j < kN; ++j)
        for (int i = 0; i < kN; ++i) {
          const double r = (fr.shape.cellCenter(i, j, k) - c).norm();
          fr.density(i, j, k) = float(std::max(0.0, 1 - r / 0.4));
          fr.temperature(i, j, k) = float(std::max(0.0, 300 * (1 - r / 0.3)));
          fr.fuel(i, j, k) = r < 0.1 ? 1.0f : 0.0f;
          fr.surface(i, j, k) = float(r - 0.25);
          fr.u(i, j, k) = float(r < 0.45) * float(j - kN / 2) * 0.01f;
          fr.v(i, j, k) = float(r < 0.45) * float(kN / 2 - i) * 0.01f;
          fr.w(i, j, k) = float(r < 0.45) * 0.1f;
        }
    return fr;
  }();
  return f;
}

void BM_WriteVdbFrame128(benchmark::State& st) {
  tbb::global_control threads(tbb::global_control::max_allowed_parallelism, std::size_t(st.range(0)));
  const Frame& f = frame128();
  const float band = float(3 * f.shape.dx);
  for (auto _ : st)
    mb::writeVdbFrame(benchDir() / "fluid.vdb", f.shape,
                      {{"density", &f.density, false, 0, 1e-4f},
                       {"temperature", &f.temperature, false, 0, 1e-4f},
                       {"fuel", &f.fuel, false, 0, 0},
                       {"surface", &f.surface, true, band, 0}},
                      {{"vel", &f.u, &f.v, &f.w, 0}}, {{"time", 1.0}});
  st.counters["file_MB"] = double(fs::file_size(benchDir() / "fluid.vdb")) / 1e6;
}
BENCHMARK(BM_WriteVdbFrame128)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(5);

void BM_WritePlyPoints(benchmark::State& st) {
  const std::size_t n = 1'000'000;
  std::vector<mb::Vec3f> p(n, mb::Vec3f(0.1f, 0.2f, 0.3f));
  std::vector<float> a(n, 1.0f), b(n, 2.0f), c(n, 3.0f);
  for (auto _ : st) mb::writePly(benchDir() / "particles.ply", p, {}, {{"vx", &a}, {"vy", &b}, {"vz", &c}});
  st.SetItemsProcessed(std::int64_t(st.iterations() * n));
}
BENCHMARK(BM_WritePlyPoints)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  fs::remove_all(benchDir());
  return 0;
}

/// A mesh shape's level set as the scene loader makes it: the table of scenes/meshes at a 2 mm voxel (312 x 212
/// x 312 cells, 20.6M, 82 MB), band 4. fill_ratio: the time over that of filling the same array once (the
/// memory bandwidth the dense copy cannot beat).
void BM_MeshToLevelSetTable2mm(benchmark::State& st) {
  tbb::global_control threads(tbb::global_control::max_allowed_parallelism, std::size_t(st.range(0)));
  const mb::TriangleMesh mesh = mb::readObj(fs::path(MELTBURN_SOURCE_DIR) / "scenes/meshes/table.obj");
  mb::GridShape g;
  g.dx = 0.002;
  g.nx = 312, g.ny = 212, g.nz = 312;
  g.origin = mb::Vec3d(-0.3, 0.0, -0.3) - mb::Vec3d::Constant(6 * g.dx);
  mb::Array3f phi;
  phi.resize(g.nx, g.ny, g.nz);
  const auto t0 = std::chrono::steady_clock::now();
  phi.resize(g.nx, g.ny, g.nz, 1.0f);
  benchmark::DoNotOptimize(phi.ptr());
  const double fill = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto t1 = std::chrono::steady_clock::now();
  for (auto _ : st) mb::meshToLevelSet(mesh, g, 4, phi);
  const double each = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count() / double(st.iterations());
  st.SetItemsProcessed(std::int64_t(st.iterations() * phi.size()));
  st.counters["fill_ratio"] = each / fill;
}
BENCHMARK(BM_MeshToLevelSetTable2mm)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

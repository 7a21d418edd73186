// bench_lod: the lod stage's own work on a real production, without the engine: every tile read
// (citylod's readers, ingest defaults: the padding fill included), then the whole quadtree built
// level by level with buildParent (simplify, retexture, sampled Hausdorff), as the
// Lod.MeasureProduction5Pyramid measurement does. Prints per level the process CPU and wall
// seconds of ingest and of buildParent, the Hausdorff seconds and the retexture stats, and a
// total line. --dump DIR writes every node's output (positions, indices, UVs, page textures,
// geometric error) so that two builds of this bench (before / after a change) can be compared
// byte for byte (`cmp -r`). bench/retexture/build_time.sh runs it against a "before" binary.
//
// Usage: bench_lod [--production DIR] [--threads N] [--repeat N] [--dump DIR]
#include <tbb/global_control.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <time.h>

#include "stages/ingest/ingest.h"
#include "stages/lod/lod.h"

using namespace citylod;

namespace {

double cpuSeconds() {  // process CPU time, all threads
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

double secondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

template <class T>
void writeVector(std::ofstream& o, const std::vector<T>& v) {
  const std::uint64_t n = v.size();
  o.write(reinterpret_cast<const char*>(&n), sizeof n);
  if (n) o.write(reinterpret_cast<const char*>(v.data()), std::streamsize(n * sizeof(T)));
}

void dumpNode(const std::string& dir, const TileKey& key, const LodResult& r) {
  const std::string base = dir + "/" + key.name();
  std::ofstream o(base + ".mesh", std::ios::binary);
  writeVector(o, r.mesh.positions);
  writeVector(o, r.mesh.indices);
  writeVector(o, r.mesh.uvs);
  writeVector(o, r.mesh.faceTexture);
  const double e[3] = {r.info.geometricError, r.hausdorff.forward.max, r.hausdorff.backward.max};
  o.write(reinterpret_cast<const char*>(e), sizeof e);
  for (std::size_t t = 0; t < r.mesh.textures.size(); ++t) {
    std::ofstream tf(base + ".tex" + std::to_string(t) + ".jpg", std::ios::binary);
    tf.write(reinterpret_cast<const char*>(r.mesh.textures[t].bytes.data()), std::streamsize(r.mesh.textures[t].bytes.size()));
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::string prod = "../shared/data/cc-osgb-production5", dump;
  int threads = 2, repeat = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--production") prod = next();
    else if (a == "--threads") threads = std::max(1, std::atoi(next().c_str()));
    else if (a == "--repeat") repeat = std::max(1, std::atoi(next().c_str()));
    else if (a == "--dump") dump = next();
    else {
      std::fprintf(stderr, "usage: bench_lod [--production DIR] [--threads N] [--repeat N] [--dump DIR]\n");
      return 2;
    }
  }
  tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
  if (!dump.empty()) std::filesystem::create_directories(dump);
  const IngestOptions io;
  const IngestPlan plan = planInput(prod, io);
  if (plan.sources.empty()) {
    std::fprintf(stderr, "%s: no tiles\n%s", prod.c_str(), plan.diagnostics.summary().c_str());
    return 1;
  }
  std::printf("| run | level | nodes | triangles | cpu s | wall s | hausdorff s (wall) |\n");
  std::printf("|---|---|---|---|---|---|---|\n");
  double totalCpu = 0, totalWall = 0, lodCpu = 0, lodWall = 0, ingestCpu = 0;
  for (int rep = 0; rep < repeat; ++rep) {
    std::map<TileKey, std::pair<NodeInfo, Mesh>> level;
    const double c0 = cpuSeconds();
    const auto t0 = std::chrono::steady_clock::now();
    std::uint64_t leafTris = 0;
    for (const auto& src : plan.sources) {
      IngestResult res = readTile(src, plan, io);
      if (res.diagnostics.hasErrors()) {
        std::fprintf(stderr, "%s", res.diagnostics.summary().c_str());
        return 1;
      }
      NodeInfo n;
      n.key = src.key;
      n.triangles = res.mesh.triangleCount();
      n.sourceTriangles = n.triangles;
      n.contentBounds = n.subtreeBounds = res.mesh.bounds();
      leafTris += n.triangles;
      level[src.key] = {n, std::move(res.mesh)};
    }
    const double ic = cpuSeconds() - c0, iw = secondsSince(t0);
    std::printf("| %d | ingest (L%d) | %zu | %llu | %.2f | %.2f | |\n", rep + 1, plan.frame.leafLevel, level.size(),
                (unsigned long long)leafTris, ic, iw);
    const LodOptions o;
    double repLodCpu = 0, repLodWall = 0;
    for (int l = plan.frame.leafLevel - 1; l >= 0; --l) {
      std::map<TileKey, std::vector<std::pair<NodeInfo, Mesh>>> groups;
      for (auto& [k, v] : level) groups[k.parent()].push_back(std::move(v));
      level.clear();
      const double lc0 = cpuSeconds();
      const auto lt0 = std::chrono::steady_clock::now();
      double haus = 0;
      std::uint64_t tris = 0;
      for (auto& [pk, kids] : groups) {
        LodResult r = buildParent(pk, std::move(kids), plan.frame, o);
        if (r.diagnostics.hasErrors()) {
          std::fprintf(stderr, "%s", r.diagnostics.summary().c_str());
          return 1;
        }
        haus += r.hausdorffSeconds;
        tris += r.mesh.triangleCount();
        if (!dump.empty() && rep == 0) dumpNode(dump, pk, r);
        level[pk] = {r.info, std::move(r.mesh)};
      }
      const double lc = cpuSeconds() - lc0, lw = secondsSince(lt0);
      repLodCpu += lc;
      repLodWall += lw;
      std::printf("| %d | L%d | %zu | %llu | %.2f | %.2f | %.2f |\n", rep + 1, l, groups.size(), (unsigned long long)tris, lc,
                  lw, haus);
    }
    const double tc = cpuSeconds() - c0, tw = secondsSince(t0);
    std::printf("| %d | total | | | %.2f | %.2f | |\n", rep + 1, tc, tw);
    totalCpu += tc;
    totalWall += tw;
    lodCpu += repLodCpu;
    lodWall += repLodWall;
    ingestCpu += ic;
  }
  std::printf("\nmean of %d: ingest cpu %.2f s, lod cpu %.2f s, lod wall %.2f s, total cpu %.2f s, total wall %.2f s\n", repeat,
              ingestCpu / repeat, lodCpu / repeat, lodWall / repeat, totalCpu / repeat, totalWall / repeat);
  return 0;
}

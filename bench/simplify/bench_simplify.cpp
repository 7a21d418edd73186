// bench_simplify: citylod's quadric simplifier against meshoptimizer 0.18 (meshopt_simplify)
// and OpenMesh's Decimater (quadric + normal flipping) on one real ContextCapture tile.
//
// Usage: bench_simplify [--rounds N] [--repeat N] [--footprint minX minY maxX maxY] [--ratio R] file.obj...
// Input: --production DIR reads a tile with citylod's own readers (default: Tile_+000_+012),
// or OBJ files (e.g. the tile's L19 .osgb files converted by bench/simplify/make_obj.sh).
// Every method gets the same tile; speed is input triangles per second of the simplify call
// alone, single thread, best of N runs; error is measured the same way for all: distance of
// every input position and triangle centroid to the output surface (max and mean, metres).
#include <algorithm>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <numeric>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include "stages/simplify/simplify.h"

#ifdef CITYLOD_BENCH_MESHOPT
#include <meshoptimizer.h>
#endif
#ifdef CITYLOD_BENCH_OPENMESH
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Tools/Decimater/DecimaterT.hh>
#include <OpenMesh/Tools/Decimater/ModNormalFlippingT.hh>
#include <OpenMesh/Tools/Decimater/ModQuadricT.hh>
#endif

#include "stages/ingest/ingest.h"

using namespace citylod;

namespace {

/// Reads OBJ files (v, vt, f with v/vt, usemtl) into one wedge mesh; each usemtl of each file
/// is one texture id. UV v is flipped to the glTF convention.
bool readObjs(const std::vector<std::string>& files, Mesh& mesh) {
  std::uint32_t textureBase = 0;
  for (const auto& path : files) {
    std::ifstream in(path);
    if (!in) {
      std::fprintf(stderr, "cannot open %s\n", path.c_str());
      return false;
    }
    std::vector<double> v;
    std::vector<float> vt;
    std::unordered_map<std::uint64_t, std::uint32_t> wedge;
    std::unordered_map<std::string, std::uint32_t> materials;
    std::uint32_t texture = kNoTexture;
    std::string line;
    while (std::getline(in, line)) {
      if (line.size() < 2) continue;
      const char* s = line.c_str();
      if (s[0] == 'v' && s[1] == ' ') {
        char* e;
        const double x = std::strtod(s + 2, &e), y = std::strtod(e, &e), z = std::strtod(e, &e);
        v.insert(v.end(), {x, y, z});
      } else if (s[0] == 'v' && s[1] == 't') {
        char* e;
        const float a = std::strtof(s + 3, &e), b = std::strtof(e, &e);
        vt.insert(vt.end(), {a, 1.0f - b});
      } else if (line.rfind("usemtl", 0) == 0) {
        const std::string name = line.substr(7);
        auto it = materials.find(name);
        if (it == materials.end()) it = materials.emplace(name, textureBase + std::uint32_t(materials.size())).first;
        texture = it->second;
      } else if (s[0] == 'f' && s[1] == ' ') {
        std::istringstream fs(line.substr(2));
        std::string tok;
        std::vector<std::uint32_t> corners;
        while (fs >> tok) {
          const long pi = std::strtol(tok.c_str(), nullptr, 10);
          const auto slash = tok.find('/');
          const long ti = slash == std::string::npos ? 0 : std::strtol(tok.c_str() + slash + 1, nullptr, 10);
          const std::uint64_t k = std::uint64_t(pi) << 32 | std::uint64_t(ti);
          auto it = wedge.find(k);
          if (it == wedge.end()) {
            it = wedge.emplace(k, std::uint32_t(mesh.vertexCount())).first;
            const std::size_t p = std::size_t(pi - 1);
            mesh.positions.insert(mesh.positions.end(), {v[3 * p], v[3 * p + 1], v[3 * p + 2]});
            if (ti > 0) mesh.uvs.insert(mesh.uvs.end(), {vt[2 * std::size_t(ti - 1)], vt[2 * std::size_t(ti - 1) + 1]});
            else mesh.uvs.insert(mesh.uvs.end(), {0.0f, 0.0f});
          }
          corners.push_back(it->second);
        }
        for (std::size_t i = 2; i < corners.size(); ++i) {
          mesh.indices.insert(mesh.indices.end(), {corners[0], corners[i - 1], corners[i]});
          mesh.faceTexture.push_back(texture);
        }
      }
    }
    textureBase += std::uint32_t(materials.size());
  }
  mesh.textures.resize(textureBase);
  return true;
}

/// Position-welded copy: one vertex per bit-exact position.
void positionWeld(const Mesh& m, std::vector<double>& pos, std::vector<std::uint32_t>& idx) {
  std::unordered_map<std::string, std::uint32_t> ids;
  std::vector<std::uint32_t> remap(m.vertexCount());
  pos.clear();
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const std::string k(reinterpret_cast<const char*>(&m.positions[3 * v]), 24);
    auto it = ids.find(k);
    if (it == ids.end()) {
      it = ids.emplace(k, std::uint32_t(pos.size() / 3)).first;
      pos.insert(pos.end(), &m.positions[3 * v], &m.positions[3 * v] + 3);
    }
    remap[v] = it->second;
  }
  idx.resize(m.indices.size());
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = remap[m.indices[i]];
}

double pointTriangleDistance(const double* p, const double* a, const double* b, const double* c) {
  double ab[3], ac[3], ap[3], bp[3], cp[3];
  for (int i = 0; i < 3; ++i) {
    ab[i] = b[i] - a[i];
    ac[i] = c[i] - a[i];
    ap[i] = p[i] - a[i];
    bp[i] = p[i] - b[i];
    cp[i] = p[i] - c[i];
  }
  auto dot = [](const double* u, const double* w) { return u[0] * w[0] + u[1] * w[1] + u[2] * w[2]; };
  double v = 0, w = 0;
  const double d1 = dot(ab, ap), d2 = dot(ac, ap), d3 = dot(ab, bp), d4 = dot(ac, bp), d5 = dot(ab, cp),
               d6 = dot(ac, cp);
  const double vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
  if (d1 <= 0 && d2 <= 0) {
  } else if (d3 >= 0 && d4 <= d3) {
    v = 1;
  } else if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    v = d1 / (d1 - d3);
  } else if (d6 >= 0 && d5 <= d6) {
    w = 1;
  } else if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    w = d2 / (d2 - d6);
  } else if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    v = 1 - w;
  } else {
    const double den = 1 / (va + vb + vc);
    v = vb * den;
    w = vc * den;
  }
  double d = 0;
  for (int i = 0; i < 3; ++i) {
    const double q = a[i] + ab[i] * v + ac[i] * w - p[i];
    d += q * q;
  }
  return std::sqrt(d);
}

struct ErrorStats {
  double max = 0, mean = 0;
};

/// Distance of the input's positions and triangle centroids to the output surface, through a
/// uniform grid of the output triangles' boxes.
ErrorStats measureError(const std::vector<double>& inPos, const std::vector<std::uint32_t>& inIdx,
                        const std::vector<double>& outPos, const std::vector<std::uint32_t>& outIdx) {
  double lo[3] = {HUGE_VAL, HUGE_VAL, HUGE_VAL}, hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
  for (std::size_t i = 0; i < inPos.size(); ++i) {
    lo[i % 3] = std::min(lo[i % 3], inPos[i]);
    hi[i % 3] = std::max(hi[i % 3], inPos[i]);
  }
  const std::size_t nt = outIdx.size() / 3;
  const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
  const double cell = std::max(extent / std::cbrt(double(nt) * 2.0 + 1), 1e-6);
  int dim[3];
  for (int i = 0; i < 3; ++i) dim[i] = std::max(1, int((hi[i] - lo[i]) / cell) + 1);
  auto cellOf = [&](double x, int a) { return std::clamp(int((x - lo[a]) / cell), 0, dim[a] - 1); };
  std::vector<std::vector<std::uint32_t>> grid(std::size_t(dim[0]) * std::size_t(dim[1]) * std::size_t(dim[2]));
  auto at = [&](int x, int y, int z) -> std::vector<std::uint32_t>& {
    return grid[(std::size_t(z) * std::size_t(dim[1]) + std::size_t(y)) * std::size_t(dim[0]) + std::size_t(x)];
  };
  for (std::size_t t = 0; t < nt; ++t) {
    int a[3], b[3];
    for (int k = 0; k < 3; ++k) {
      double mn = HUGE_VAL, mx = -HUGE_VAL;
      for (int c = 0; c < 3; ++c) {
        mn = std::min(mn, outPos[3 * outIdx[3 * t + std::size_t(c)] + std::size_t(k)]);
        mx = std::max(mx, outPos[3 * outIdx[3 * t + std::size_t(c)] + std::size_t(k)]);
      }
      a[k] = cellOf(mn, k);
      b[k] = cellOf(mx, k);
    }
    for (int z = a[2]; z <= b[2]; ++z)
      for (int y = a[1]; y <= b[1]; ++y)
        for (int x = a[0]; x <= b[0]; ++x) at(x, y, z).push_back(std::uint32_t(t));
  }
  ErrorStats s;
  std::size_t n = 0;
  std::vector<std::uint32_t> seen(nt, ~0u);
  std::uint32_t stamp = 0;
  auto probe = [&](const double* p) {
    const int c[3] = {cellOf(p[0], 0), cellOf(p[1], 1), cellOf(p[2], 2)};
    double best = HUGE_VAL;
    ++stamp;
    for (int r = 0; r < std::max({dim[0], dim[1], dim[2]}); ++r) {
      if (best <= (r - 1) * cell) break;  // every unvisited cell lies further than best
      for (int z = c[2] - r; z <= c[2] + r; ++z)
        for (int y = c[1] - r; y <= c[1] + r; ++y)
          for (int x = c[0] - r; x <= c[0] + r; ++x) {
            if (std::max({std::abs(x - c[0]), std::abs(y - c[1]), std::abs(z - c[2])}) != r) continue;
            if (x < 0 || y < 0 || z < 0 || x >= dim[0] || y >= dim[1] || z >= dim[2]) continue;
            for (std::uint32_t t : at(x, y, z)) {
              if (seen[t] == stamp) continue;
              seen[t] = stamp;
              best = std::min(best, pointTriangleDistance(p, &outPos[3 * outIdx[3 * t]], &outPos[3 * outIdx[3 * t + 1]],
                                                          &outPos[3 * outIdx[3 * t + 2]]));
            }
          }
    }
    s.max = std::max(s.max, best);
    s.mean += best;
    ++n;
  };
  for (std::size_t v = 0; v < inPos.size() / 3; ++v) probe(&inPos[3 * v]);
  for (std::size_t t = 0; t < inIdx.size() / 3; ++t) {
    double c[3];
    for (int k = 0; k < 3; ++k)
      c[k] = (inPos[3 * inIdx[3 * t] + std::size_t(k)] + inPos[3 * inIdx[3 * t + 1] + std::size_t(k)] +
              inPos[3 * inIdx[3 * t + 2] + std::size_t(k)]) / 3;
    probe(c);
  }
  s.mean /= double(std::max<std::size_t>(n, 1));
  return s;
}

/// UV charts: triangles connected through shared wedge vertices.
std::size_t countCharts(const Mesh& m) {
  std::vector<std::uint32_t> parent(m.vertexCount());
  std::iota(parent.begin(), parent.end(), 0u);
  std::function<std::uint32_t(std::uint32_t)> find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (std::size_t t = 0; t < m.triangleCount(); ++t)
    for (int k = 1; k < 3; ++k) {
      const std::uint32_t a = find(m.indices[3 * t]), b = find(m.indices[3 * t + std::size_t(k)]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  std::size_t n = 0;
  std::vector<char> used(m.vertexCount(), 0);
  for (auto v : m.indices) used[v] = 1;
  for (std::uint32_t v = 0; v < m.vertexCount(); ++v) n += used[v] && find(v) == v;
  return n;
}

struct Row {
  std::string method;
  double bestSeconds = 0, medianSeconds = 0;
  std::vector<double> allMedians;
  std::size_t inTris = 0, outTris = 0;
  ErrorStats error;
  double declared = -1;  ///< the method's own error figure, metres (-1: none)
  std::string note;
};

/// CPU time of this thread: on a shared machine it moves far less than wall time (other
/// processes' time slices are not counted; cache and clock effects remain).
struct Clock {
  using time_point = double;
  static double now() {
    timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
  }
};
double seconds(double d) { return d; }

/// Runs `once` (returns seconds of the timed part) `repeat` times; best and median.
void timeIt(int repeat, const std::function<double()>& once, Row& row) {
  std::vector<double> t;
  for (int i = 0; i < repeat; ++i) t.push_back(once());
  std::sort(t.begin(), t.end());
  row.bestSeconds = t.front();
  row.medianSeconds = t[t.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  int repeat = 3, rounds = 5;
  double fp[4] = {0, 1200, 100, 1300};  // Tile_+000_+012 of cc-osgb-production5: 100 m tiles
  double ratio = 0.25;
  bool onlyCitylod = false;  // for profiling
  std::vector<std::string> files;
  std::string production, tileName = "Tile_+000_+012";
  bool footprintGiven = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--production" && i + 1 < argc) { production = argv[++i]; continue; }
    if (a == "--tile" && i + 1 < argc) { tileName = argv[++i]; continue; }
    if (a == "--footprint") footprintGiven = true;
    if (a == "--repeat" && i + 1 < argc) repeat = std::atoi(argv[++i]);
    else if (a == "--rounds" && i + 1 < argc) rounds = std::max(1, std::atoi(argv[++i]));
    else if (a == "--ratio" && i + 1 < argc) ratio = std::atof(argv[++i]);
    else if (a == "--only-citylod") onlyCitylod = true;
    else if (a == "--footprint" && i + 4 < argc)
      for (double& f : fp) f = std::atof(argv[++i]);
    else files.push_back(a);
  }
  Mesh input;
  if (!production.empty()) {
    // Read the tile with citylod's own reader; its footprint comes from the quadtree frame.
    const IngestPlan plan = planInput(production, IngestOptions{});
    const SourceRecord* src = nullptr;
    for (const auto& s : plan.sources)
      if (s.name == tileName) src = &s;
    if (!src) {
      std::fprintf(stderr, "%s: no tile %s\n%s", production.c_str(), tileName.c_str(), plan.diagnostics.summary().c_str());
      return 1;
    }
    IngestResult r = readTile(*src, plan, IngestOptions{});
    if (r.diagnostics.hasErrors()) {
      std::fprintf(stderr, "%s", r.diagnostics.summary().c_str());
      return 1;
    }
    input = std::move(r.mesh);
    if (!footprintGiven) {
      const auto f = plan.frame.footprint(src->key);
      for (int k = 0; k < 4; ++k) fp[k] = f[std::size_t(k)];
    }
  } else if (files.empty()) {
    std::fprintf(stderr, "usage: bench_simplify [--rounds N] [--repeat N] [--ratio R] [--footprint minX minY maxX maxY] "
                         "(--production DIR [--tile NAME] | file.obj...)\n");
    return 2;
  } else if (!readObjs(files, input)) {
    return 1;
  }
  const std::size_t rawVertices = input.vertexCount();
  weldExact(input);
  std::vector<double> wpos;
  std::vector<std::uint32_t> widx;
  positionWeld(input, wpos, widx);
  const std::size_t nt = input.triangleCount();

  // Wedge statistics: how much of the tile is seam.
  std::vector<std::uint32_t> wedges(wpos.size() / 3, 0);
  {
    std::vector<std::uint32_t> firstPos(input.vertexCount());
    for (std::size_t i = 0; i < input.indices.size(); ++i) firstPos[input.indices[i]] = widx[i];
    for (std::size_t v = 0; v < input.vertexCount(); ++v) ++wedges[firstPos[v]];
  }
  std::size_t seam2 = 0, seam3 = 0;
  for (auto w : wedges) {
    seam2 += w == 2;
    seam3 += w >= 3;
  }
  const auto locked = lockFootprintBorder(input, fp[0], fp[1], fp[2], fp[3], 0.5);
  const std::size_t lockedCount = std::size_t(std::count(locked.begin(), locked.end(), 1));
  std::printf("input: %zu triangles, %zu wedge vertices (%zu before exact weld), %zu positions, %zu UV charts, %zu textures\n",
              nt, input.vertexCount(), rawVertices, wpos.size() / 3, countCharts(input), input.textures.size());
  std::printf("positions with 2 wedges %.1f%%, with 3+ wedges %.1f%%; footprint-locked vertices %zu\n",
              100.0 * double(seam2) / double(wedges.size()), 100.0 * double(seam3) / double(wedges.size()), lockedCount);

  std::vector<Row> rows;
  int round = 0;
  // Rounds interleave the methods so that the machine's noise hits them alike; best of all.
  auto addRow = [&](Row& row) {
    for (auto& r : rows)
      if (r.method == row.method) {
        r.bestSeconds = std::min(r.bestSeconds, row.bestSeconds);
        r.allMedians.push_back(row.medianSeconds);
        return;
      }
    row.allMedians.push_back(row.medianSeconds);
    rows.push_back(row);
  };
  auto measure = [&](const std::vector<double>& p, const std::vector<std::uint32_t>& ix) {
    return round == 0 ? measureError(wpos, widx, p, ix) : ErrorStats{};
  };
  for (round = 0; round < rounds; ++round) {
  auto runCitylod = [&](const std::string& name, SimplifyOptions o) {
    Row row;
    row.method = name;
    row.inTris = nt;
    Mesh out;
    SimplifyResult res;
    timeIt(repeat, [&] {
      Mesh m = input;
      const auto t0 = Clock::now();
      res = simplifyMesh(m, o);
      const double s = seconds(Clock::now() - t0);
      out = std::move(m);
      return s;
    }, row);
    row.outTris = out.triangleCount();
    row.declared = res.maxError;
    row.error = measure(out.positions, out.indices);
    char buf[96];
    std::snprintf(buf, sizeof buf, "%u passes%s", res.passes, res.stalled ? ", stalled" : "");
    row.note = buf;
    addRow(row);
    return row;
  };

  SimplifyOptions base;
  base.targetRatio = ratio;
  base.locked = locked;
  SimplifyOptions seams = base;
  const Row kept = runCitylod("citylod, seams kept, footprint locked", seams);
  SimplifyOptions bounded = base;
  bounded.maxError = 1.0;
  const Row keptBounded = runCitylod("citylod, seams kept, footprint locked, maxError 1 m", bounded);
  SimplifyOptions welded = base;
  welded.ignoreSeams = true;
  const Row ign = runCitylod("citylod, ignoreSeams, footprint locked", welded);

#ifdef CITYLOD_BENCH_MESHOPT
  if (!onlyCitylod) {
  std::vector<float> fpos(wpos.begin(), wpos.end());
  const float scale = meshopt_simplifyScale(fpos.data(), fpos.size() / 3, 12);
  auto runMeshopt = [&](const std::string& name, double r, unsigned opts) {
    Row row;
    row.method = name;
    row.inTris = nt;
    std::vector<std::uint32_t> dst(widx.size());
    std::size_t count = 0;
    float err = 0;
    const std::size_t targetIndices = std::size_t(double(nt) * r) * 3;
    timeIt(repeat, [&] {
      const auto t0 = Clock::now();
      count = meshopt_simplify(dst.data(), widx.data(), widx.size(), fpos.data(), fpos.size() / 3, 12, targetIndices,
                               1.0f, opts, &err);
      return seconds(Clock::now() - t0);
    }, row);
    dst.resize(count);
    row.outTris = count / 3;
    row.declared = double(err) * double(scale);
    row.error = measure(wpos, dst);
    addRow(row);
  };
  char name[128];
  std::snprintf(name, sizeof name, "meshopt 0.18, target %.0f%%", ratio * 100);
  runMeshopt(name, ratio, 0);
  std::snprintf(name, sizeof name, "meshopt 0.18 LockBorder, target %.0f%%", ratio * 100);
  runMeshopt(name, ratio, meshopt_SimplifyLockBorder);
  const double keptRatio = double(kept.outTris) / double(nt);
  std::snprintf(name, sizeof name, "meshopt 0.18, at seams-kept ratio %.1f%%", keptRatio * 100);
  runMeshopt(name, keptRatio, 0);
  std::snprintf(name, sizeof name, "meshopt 0.18 LockBorder, at seams-kept ratio %.1f%%", keptRatio * 100);
  runMeshopt(name, keptRatio, meshopt_SimplifyLockBorder);
  const double boundedRatio = double(keptBounded.outTris) / double(nt);
  std::snprintf(name, sizeof name, "meshopt 0.18, at seams-kept maxError-1m ratio %.1f%%", boundedRatio * 100);
  runMeshopt(name, boundedRatio, 0);
  {
    SimplifyOptions o = base;
    o.targetRatio = keptRatio;
    o.ignoreSeams = true;
    std::snprintf(name, sizeof name, "citylod, ignoreSeams, at seams-kept ratio %.1f%%", keptRatio * 100);
    runCitylod(name, o);
  }
  }
#endif

#ifdef CITYLOD_BENCH_OPENMESH
  if (!onlyCitylod && round == 0) {  // seconds per run: once is enough
    omerr().disable();  // one line per non-manifold input face otherwise
    struct Traits : OpenMesh::DefaultTraits {
      typedef OpenMesh::Vec3d Point;
      typedef OpenMesh::Vec3d Normal;
    };
    typedef OpenMesh::TriMesh_ArrayKernelT<Traits> OMesh;
    Row row;
    row.method = "OpenMesh Decimater (quadric + normal flip), footprint locked";
    row.inTris = nt;
    std::vector<std::uint8_t> posLocked(wpos.size() / 3, 0);
    for (std::size_t i = 0; i < input.indices.size(); ++i)
      if (locked[input.indices[i]]) posLocked[widx[i]] = 1;
    std::vector<double> opos;
    std::vector<std::uint32_t> oidx;
    std::size_t skipped = 0;
    timeIt(1, [&] {
      OMesh om;
      std::vector<OMesh::VertexHandle> vh(wpos.size() / 3);
      for (std::size_t v = 0; v < vh.size(); ++v) vh[v] = om.add_vertex(OMesh::Point(wpos[3 * v], wpos[3 * v + 1], wpos[3 * v + 2]));
      skipped = 0;
      for (std::size_t t = 0; t < nt; ++t)
        if (!om.add_face(vh[widx[3 * t]], vh[widx[3 * t + 1]], vh[widx[3 * t + 2]]).is_valid()) ++skipped;
      om.request_vertex_status();
      om.request_edge_status();
      om.request_face_status();
      om.request_face_normals();
      om.update_face_normals();
      for (std::size_t v = 0; v < vh.size(); ++v)
        if (posLocked[v]) om.status(vh[v]).set_locked(true);
      const auto t0 = Clock::now();
      OpenMesh::Decimater::DecimaterT<OMesh> dec(om);
      OpenMesh::Decimater::ModQuadricT<OMesh>::Handle hq;
      OpenMesh::Decimater::ModNormalFlippingT<OMesh>::Handle hn;
      dec.add(hq);
      dec.add(hn);
      dec.module(hq).unset_max_err();
      dec.initialize();
      dec.decimate_to_faces(0, std::size_t(double(nt) * ratio));
      om.garbage_collection();
      const double s = seconds(Clock::now() - t0);
      opos.clear();
      oidx.clear();
      for (auto v : om.vertices()) {
        const auto p = om.point(v);
        opos.insert(opos.end(), {p[0], p[1], p[2]});
      }
      for (auto f : om.faces())
        for (auto v : om.fv_range(f)) oidx.push_back(std::uint32_t(v.idx()));
      return s;
    }, row);
    row.outTris = oidx.size() / 3;
    row.error = measure(opos, oidx);
    char buf[96];
    std::snprintf(buf, sizeof buf, "%zu non-manifold input faces skipped", skipped);
    row.note = buf;
    addRow(row);
  }
#endif

  }  // rounds
  for (auto& r : rows) {
    std::sort(r.allMedians.begin(), r.allMedians.end());
    r.medianSeconds = r.allMedians[r.allMedians.size() / 2];
  }
  double meshoptRate = 0;
  for (const auto& r : rows)
    if (r.method.rfind("meshopt 0.18, target", 0) == 0) meshoptRate = double(r.inTris) / r.bestSeconds;
  std::printf("\n| method | CPU ms best (median) | M input tris/s | vs meshopt | output tris (ratio) | max / mean distance, m | own error, m | note |\n");
  std::printf("|---|---|---|---|---|---|---|---|\n");
  for (const auto& r : rows) {
    const double rate = double(r.inTris) / r.bestSeconds;
    std::printf("| %s | %.1f (%.1f) | %.2f | %.2fx | %zu (%.1f%%) | %.3f / %.4f | %s | %s |\n", r.method.c_str(),
                r.bestSeconds * 1e3, r.medianSeconds * 1e3, rate / 1e6, meshoptRate > 0 ? rate / meshoptRate : 0.0,
                r.outTris, 100.0 * double(r.outTris) / double(r.inTris), r.error.max, r.error.mean,
                r.declared >= 0 ? std::to_string(r.declared).substr(0, 6).c_str() : "-", r.note.c_str());
  }
  return 0;
}

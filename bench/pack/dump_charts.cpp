// pack_dump_charts PRODUCTION TILE OUT: writes the UV charts of one ContextCapture OSGB tile's
// finest level (connected components of triangles in UV space, per texture: triangles that share
// a UV-identical vertex), scaled to texels by their texture's size, as a chart file (chart_file.h).
// These are the *source* charts (the old source-chart vote packed charts like them); they are not
// what the default build packs.
//
// pack_dump_charts --built PREFIX [--rank K OUT]...: the chart sets a build handed the packer.
// The default build grows its charts on the simplified mesh (lod.charts: grow), so its sets exist
// only inside the LOD phase; a build run with CITYLOD_RETEXTURE_DUMP_CHARTS=PREFIX writes each
// packCharts call's charts (stages/retexture/layout.cpp, first density attempt) as PREFIX.N.charts,
// N in call order (which varies with the build's threads). This mode reads every PREFIX.N.charts,
// orders the sets by triangles (then charts, then N), largest first, prints one line per set
// (rank, file, charts, triangles, median triangles a chart) and writes the set of rank K to OUT for
// each --rank K OUT. Example (production5, the default config, six rebuilt atlases):
//   CITYLOD_RETEXTURE_DUMP_CHARTS=/tmp/d citylod build -c configs/production5.yaml
//       ../shared/data/cc-osgb-production5 /tmp/p5 --threads 2 --force      (one command line)
//   pack_dump_charts --built /tmp/d --rank 0 bench/pack/data/p5grow_L1_largest.charts
//       --rank 5 bench/pack/data/p5grow_L0_root.charts                     (one command line)
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <numeric>
#include <string>
#include <tuple>
#include <vector>

#include "bench/pack/chart_file.h"
#include "stages/ingest/osgb/osgb_reader.h"

namespace {
std::uint32_t find(std::vector<std::uint32_t>& p, std::uint32_t i) {
  while (p[i] != i) i = p[i] = p[p[i]];
  return i;
}


int builtSets(int argc, char** argv) {
  namespace fs = std::filesystem;
  using citylod::pack::bench::ChartAtlas;
  const fs::path prefix = argv[2];
  const fs::path dir = prefix.has_parent_path() ? prefix.parent_path() : fs::path(".");
  const std::string stem = prefix.filename().string() + ".";
  struct Set {
    std::string file;
    std::size_t charts = 0, triangles = 0, median = 0;
    int n = 0;
  };
  std::vector<Set> sets;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() <= stem.size() + 7 || name.compare(0, stem.size(), stem) != 0 ||
        name.compare(name.size() - 7, 7, ".charts") != 0)
      continue;
    const std::string num = name.substr(stem.size(), name.size() - 7 - stem.size());
    if (num.empty() || num.find_first_not_of("0123456789") != std::string::npos) continue;
    std::vector<ChartAtlas> atlases;
    std::string err;
    if (!citylod::pack::bench::readChartFile(e.path().string(), atlases, err)) {
      std::fprintf(stderr, "pack_dump_charts: %s\n", err.c_str());
      return 1;
    }
    Set s;
    s.file = e.path().string();
    s.n = std::atoi(num.c_str());
    std::vector<std::size_t> per;
    for (const auto& a : atlases)
      for (const auto& c : a.charts) per.push_back(c.triangles.size()), s.triangles += c.triangles.size();
    s.charts = per.size();
    if (!per.empty()) {
      std::nth_element(per.begin(), per.begin() + std::ptrdiff_t(per.size() / 2), per.end());
      s.median = per[per.size() / 2];
    }
    sets.push_back(s);
  }
  if (sets.empty()) {
    std::fprintf(stderr, "pack_dump_charts: no %s<N>.charts in %s\n", stem.c_str(), dir.string().c_str());
    return 1;
  }
  std::sort(sets.begin(), sets.end(), [](const Set& a, const Set& b) {
    return std::tie(b.triangles, b.charts, a.n) < std::tie(a.triangles, a.charts, b.n);
  });
  for (std::size_t i = 0; i < sets.size(); ++i)
    std::printf("rank %zu  %s  %zu charts  %zu triangles  median %zu triangles a chart\n", i, sets[i].file.c_str(),
                sets[i].charts, sets[i].triangles, sets[i].median);
  for (int i = 3; i < argc; ++i) {
    if (std::strcmp(argv[i], "--rank") != 0 || i + 2 >= argc) {
      std::fprintf(stderr, "pack_dump_charts: expected --rank K OUT, got '%s'\n", argv[i]);
      return 2;
    }
    const std::size_t k = std::size_t(std::atoi(argv[i + 1]));
    const std::string out = argv[i + 2];
    i += 2;
    if (k >= sets.size()) {
      std::fprintf(stderr, "pack_dump_charts: no rank %zu (%zu sets)\n", k, sets.size());
      return 1;
    }
    fs::copy_file(sets[k].file, out, fs::copy_options::overwrite_existing, ec);
    if (ec) {
      std::fprintf(stderr, "pack_dump_charts: cannot write %s: %s\n", out.c_str(), ec.message().c_str());
      return 1;
    }
    std::printf("rank %zu -> %s\n", k, out.c_str());
  }
  return 0;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace citylod;
  if (argc >= 3 && !std::strcmp(argv[1], "--built")) return builtSets(argc, argv);
  if (argc != 4) {
    std::fprintf(stderr, "usage: pack_dump_charts PRODUCTION TILE OUT\n"
                         "       pack_dump_charts --built PREFIX [--rank K OUT]...\n");
    return 2;
  }
  const IngestPlan plan = planOsgb(argv[1], IngestOptions{});
  const SourceRecord* src = nullptr;
  for (const auto& s : plan.sources)
    if (s.name == argv[2]) src = &s;
  if (!src) {
    std::fprintf(stderr, "pack_dump_charts: no tile %s in %s\n", argv[2], argv[1]);
    return 1;
  }
  const IngestResult r = readOsgbTile(*src, plan, IngestOptions{});
  if (r.diagnostics.hasErrors()) {
    std::fprintf(stderr, "pack_dump_charts: %s\n", r.diagnostics.summary().c_str());
    return 1;
  }
  const Mesh& m = r.mesh;
  const std::size_t nt = m.triangleCount();
  std::vector<std::uint32_t> parent(nt);
  std::iota(parent.begin(), parent.end(), 0u);
  std::map<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>, std::uint32_t> firstTri;
  for (std::size_t t = 0; t < nt; ++t)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = m.indices[3 * t + std::size_t(k)];
      std::uint32_t u = 0, w = 0;
      std::memcpy(&u, &m.uvs[2 * v], 4);
      std::memcpy(&w, &m.uvs[2 * v + 1], 4);
      const auto key = std::make_tuple(m.faceTexture[t], u, w);
      const auto it = firstTri.emplace(key, std::uint32_t(t)).first;
      const std::uint32_t a = find(parent, it->second), b = find(parent, std::uint32_t(t));
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  std::vector<pack::bench::ChartAtlas> atlases(m.textures.size());
  for (std::size_t i = 0; i < m.textures.size(); ++i) {
    atlases[i].width = m.textures[i].width;
    atlases[i].height = m.textures[i].height;
  }
  std::map<std::uint32_t, std::pair<std::uint32_t, std::size_t>> chartOf;  // root -> (texture, index)
  for (std::size_t t = 0; t < nt; ++t) {
    const std::uint32_t tex = m.faceTexture[t];
    if (tex == kNoTexture) continue;
    const std::uint32_t root = find(parent, std::uint32_t(t));
    auto it = chartOf.find(root);
    if (it == chartOf.end()) {
      it = chartOf.emplace(root, std::make_pair(tex, atlases[tex].charts.size())).first;
      atlases[tex].charts.emplace_back();
    }
    auto& a = atlases[tex];
    std::array<float, 6> tri{};
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = m.indices[3 * t + std::size_t(k)];
      tri[std::size_t(2 * k)] = m.uvs[2 * v] * float(a.width);
      tri[std::size_t(2 * k + 1)] = m.uvs[2 * v + 1] * float(a.height);
    }
    a.charts[it->second.second].triangles.push_back(tri);
  }
  std::size_t charts = 0;
  for (const auto& a : atlases) charts += a.charts.size();
  if (!pack::bench::writeChartFile(argv[3], atlases)) {
    std::fprintf(stderr, "pack_dump_charts: cannot write %s\n", argv[3]);
    return 1;
  }
  std::printf("%s: %zu triangles, %zu textures, %zu charts -> %s\n", argv[2], nt, atlases.size(), charts, argv[3]);
  return 0;
}

// pack_dump_charts PRODUCTION TILE OUT: writes the UV charts of one ContextCapture OSGB tile's
// finest level (connected components of triangles in UV space, per texture: triangles that share
// a UV-identical vertex), scaled to texels by their texture's size, as a chart file (chart_file.h).
#include <cstdio>
#include <cstring>
#include <map>
#include <numeric>

#include "bench/pack/chart_file.h"
#include "stages/ingest/osgb/osgb_reader.h"

namespace {
std::uint32_t find(std::vector<std::uint32_t>& p, std::uint32_t i) {
  while (p[i] != i) i = p[i] = p[p[i]];
  return i;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace citylod;
  if (argc != 4) {
    std::fprintf(stderr, "usage: pack_dump_charts PRODUCTION TILE OUT\n");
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

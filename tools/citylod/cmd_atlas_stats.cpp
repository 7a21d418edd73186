// `citylod atlas-stats TILESET`: the atlases of a tileset read back from its glb / b3dm files
// (the 3D Tiles reader of build), per content depth: triangles, charts (a chart = triangles of
// one texture joined across an edge whose two corners carry equal positions and equal UVs),
// mean faces per chart, page texels and the exact UV coverage (sum of the triangles' UV areas
// in texels over the page texels), bytes (files and encoded textures). Issue 20's acceptance
// reads these figures (stages/retexture/README.md).
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <numeric>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "engine/core/mesh.h"
#include "stages/ingest/ingest.h"
#include "stages/ingest/tiles3d/content.h"
#include "tools/citylod/commands.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Level {
  std::uint64_t contents = 0, leaves = 0, failed = 0, triangles = 0, charts = 0, texels = 0;
  std::uint64_t fileBytes = 0, textureBytes = 0;
  double uvTexels = 0;  ///< sum of |UV area| in texels of the triangles' own pages
};

/// Charts of one content: triangles of one texture joined across an edge whose two ends have
/// bit-equal positions and bit-equal UVs (the readback of the writer's "one vertex per chart
/// corner"; vertex ids are not trusted, a writer may weld or split them).
std::uint64_t countCharts(const citylod::Mesh& m) {
  const std::size_t nf = m.triangleCount();
  std::vector<std::uint32_t> parent(nf);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  struct Corner {
    double p[3];
    float uv[2];
  };
  auto corner = [&](std::uint32_t v) {
    Corner c{};
    std::memcpy(c.p, &m.positions[3 * std::size_t(v)], sizeof c.p);
    if (m.hasUvs()) std::memcpy(c.uv, &m.uvs[2 * std::size_t(v)], sizeof c.uv);
    return c;
  };
  struct Key {
    Corner a, b;
    std::uint32_t tex;
    bool operator==(const Key& o) const {
      return std::memcmp(&a, &o.a, sizeof a) == 0 && std::memcmp(&b, &o.b, sizeof b) == 0 && tex == o.tex;
    }
  };
  struct Hash {
    std::size_t operator()(const Key& k) const {
      std::uint64_t h = 1469598103934665603ull ^ k.tex;
      const auto* bytes = reinterpret_cast<const unsigned char*>(&k.a);
      for (std::size_t i = 0; i < 2 * sizeof(Corner); ++i) h = (h ^ bytes[i]) * 1099511628211ull;
      return std::size_t(h);
    }
  };
  std::unordered_map<Key, std::uint32_t, Hash> edges;
  edges.reserve(nf * 2);
  for (std::size_t f = 0; f < nf; ++f) {
    const std::uint32_t tex = m.faceTexture.empty() ? citylod::kNoTexture : m.faceTexture[f];
    for (int c = 0; c < 3; ++c) {
      Corner a = corner(m.indices[3 * f + std::size_t(c)]), b = corner(m.indices[3 * f + std::size_t((c + 1) % 3)]);
      if (std::memcmp(&a, &b, sizeof a) > 0) std::swap(a, b);
      Key k;
      std::memset(&k, 0, sizeof k);  // padding bytes take part in the hash and comparison
      k.a = a;
      k.b = b;
      k.tex = tex;
      auto [it, inserted] = edges.emplace(k, std::uint32_t(f));
      if (!inserted) {
        const std::uint32_t x = find(it->second), y = find(std::uint32_t(f));
        if (x != y) parent[std::max(x, y)] = std::min(x, y);
      }
    }
  }
  std::uint64_t n = 0;
  for (std::size_t f = 0; f < nf; ++f) n += find(std::uint32_t(f)) == f ? 1 : 0;
  return n;
}

void addMesh(const citylod::Mesh& m, Level& l) {
  l.triangles += m.triangleCount();
  l.charts += countCharts(m);
  for (const auto& t : m.textures) {
    l.texels += std::uint64_t(t.width) * t.height;
    l.textureBytes += t.bytes.size();
  }
  if (!m.hasUvs()) return;
  for (std::size_t f = 0; f < m.triangleCount(); ++f) {
    const std::uint32_t t = m.faceTexture.empty() ? citylod::kNoTexture : m.faceTexture[f];
    if (t == citylod::kNoTexture || t >= m.textures.size()) continue;
    const float* a = &m.uvs[2 * std::size_t(m.indices[3 * f])];
    const float* b = &m.uvs[2 * std::size_t(m.indices[3 * f + 1])];
    const float* c = &m.uvs[2 * std::size_t(m.indices[3 * f + 2])];
    const double area = 0.5 * std::abs(double(b[0] - a[0]) * double(c[1] - a[1]) - double(c[0] - a[0]) * double(b[1] - a[1]));
    l.uvTexels += area * double(m.textures[t].width) * double(m.textures[t].height);
  }
}

void walk(const json& tile, const fs::path& base, int depth, std::map<int, Level>& levels, int& errors) {
  std::string uri;
  if (tile.contains("content") && tile["content"].is_object()) {
    const json& c = tile["content"];
    uri = c.contains("uri") && c["uri"].is_string() ? c["uri"].get<std::string>()
          : c.contains("url") && c["url"].is_string() ? c["url"].get<std::string>()
                                                      : std::string();
  }
  const bool leaf = !(tile.contains("children") && tile["children"].is_array() && !tile["children"].empty());
  if (!uri.empty()) {
    const fs::path p = base / citylod::tiles3d::percentDecode(uri);
    if (p.extension() == ".json") {
      std::ifstream in(p);
      const json sub = json::parse(in, nullptr, false);
      if (!sub.is_discarded() && sub.contains("root")) {
        walk(sub["root"], p.parent_path(), depth, levels, errors);
      } else {
        std::cerr << "atlas-stats: " << p.string() << ": external tileset cannot be read\n";
        ++errors;
      }
    } else if (p.extension() == ".glb" || p.extension() == ".b3dm") {
      Level& l = levels[depth];
      ++l.contents;
      l.leaves += leaf ? 1 : 0;
      std::error_code ec;
      l.fileBytes += fs::is_regular_file(p, ec) ? fs::file_size(p, ec) : 0;
      citylod::Mesh m;
      citylod::Diagnostics d;
      citylod::IngestOptions o;
      o.fillPadding = false;  // the textures as written
      if (citylod::tiles3d::readContentFile(p.string(), citylod::tiles3d::ContentPlacement{}, o, m, d)) {
        addMesh(m, l);
      } else {
        ++l.failed;
        ++errors;
        for (const auto& it : d.items)
          if (it.severity == citylod::Severity::Error) std::cerr << "atlas-stats: " << it.file << ": " << it.message << "\n";
      }
    }
  }
  if (!leaf)
    for (const auto& c : tile["children"]) walk(c, base, depth + 1, levels, errors);
}

struct Args {
  std::string tileset, json;
};

citylod::cli::Register regAtlasStats(
    "atlas-stats",
    "per level of a tileset, read back from its glb files: triangles, charts, mean faces per chart, exact UV "
    "coverage (triangle UV area / page texels), bytes",
    [](CLI::App& sub) -> citylod::cli::Action {
      auto a = std::make_shared<Args>();
      sub.add_option("tileset", a->tileset, "tileset.json (or its folder)")->required();
      sub.add_option("--json", a->json, "write the figures as JSON here");
      return [a]() {
        fs::path p = a->tileset;
        if (fs::is_directory(p)) p /= "tileset.json";
        std::ifstream in(p);
        const json root = json::parse(in, nullptr, false);
        if (root.is_discarded() || !root.contains("root")) {
          std::cerr << "atlas-stats: " << p.string() << ": not a tileset\n";
          return 2;
        }
        std::map<int, Level> levels;
        int errors = 0;
        walk(root["root"], p.parent_path(), 0, levels, errors);
        json out = json::array();
        std::printf("%-6s %8s %7s %10s %9s %11s %14s %9s %13s %13s\n", "depth", "contents", "leaves", "triangles",
                    "charts", "faces/chart", "page texels", "coverage", "file bytes", "texture bytes");
        for (const auto& [depth, l] : levels) {
          const double fpc = l.charts ? double(l.triangles) / double(l.charts) : 0;
          const double cov = l.texels ? l.uvTexels / double(l.texels) : 0;
          std::printf("%-6d %8llu %7llu %10llu %9llu %11.2f %14llu %9.4f %13llu %13llu\n", depth,
                      (unsigned long long)l.contents, (unsigned long long)l.leaves, (unsigned long long)l.triangles,
                      (unsigned long long)l.charts, fpc, (unsigned long long)l.texels, cov,
                      (unsigned long long)l.fileBytes, (unsigned long long)l.textureBytes);
          out.push_back({{"depth", depth}, {"contents", l.contents}, {"leaves", l.leaves}, {"failed", l.failed},
                         {"triangles", l.triangles}, {"charts", l.charts}, {"facesPerChart", fpc},
                         {"pageTexels", l.texels}, {"uvTexels", l.uvTexels}, {"coverage", cov},
                         {"fileBytes", l.fileBytes}, {"textureBytes", l.textureBytes}});
        }
        if (!a->json.empty()) {
          std::ofstream o(a->json);
          o << json{{"tileset", p.string()}, {"levels", out}}.dump(1) << "\n";
          if (!o) {
            std::cerr << "atlas-stats: cannot write " << a->json << "\n";
            return 2;
          }
        }
        return errors ? 1 : 0;
      };
    });

}  // namespace

// Chart-set files for the pack benchmark: the UV charts of a production's textures in texels.
// Binary, little-endian: "CLCHART1", u32 atlasCount, then per atlas u32 width, u32 height,
// u32 chartCount, and per chart u32 triangleCount followed by 6 float32 per triangle.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "stages/pack/pack.h"

namespace citylod::pack::bench {

struct ChartAtlas {
  std::uint32_t width = 0, height = 0;  ///< the source texture's size
  std::vector<Chart> charts;
};

inline bool writeChartFile(const std::string& path, const std::vector<ChartAtlas>& atlases) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return false;
  auto u32 = [&](std::uint32_t v) { std::fwrite(&v, 4, 1, f); };
  std::fwrite("CLCHART1", 1, 8, f);
  u32(std::uint32_t(atlases.size()));
  for (const auto& a : atlases) {
    u32(a.width);
    u32(a.height);
    u32(std::uint32_t(a.charts.size()));
    for (const auto& c : a.charts) {
      u32(std::uint32_t(c.triangles.size()));
      std::fwrite(c.triangles.data(), sizeof(float) * 6, c.triangles.size(), f);
    }
  }
  return std::fclose(f) == 0;
}

inline bool readChartFile(const std::string& path, std::vector<ChartAtlas>& atlases, std::string& error) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) {
    error = path + ": cannot open";
    return false;
  }
  bool ok = true;
  auto u32 = [&]() {
    std::uint32_t v = 0;
    ok = ok && std::fread(&v, 4, 1, f) == 1;
    return v;
  };
  char magic[8] = {};
  ok = std::fread(magic, 1, 8, f) == 8 && std::memcmp(magic, "CLCHART1", 8) == 0;
  const std::uint32_t n = u32();
  for (std::uint32_t i = 0; ok && i < n; ++i) {
    ChartAtlas a;
    a.width = u32();
    a.height = u32();
    const std::uint32_t nc = u32();
    for (std::uint32_t c = 0; ok && c < nc; ++c) {
      Chart ch;
      const std::uint32_t nt = u32();
      if (!ok || nt > (1u << 26)) {
        ok = false;
        break;
      }
      ch.triangles.resize(nt);
      ok = std::fread(ch.triangles.data(), sizeof(float) * 6, nt, f) == nt;
      a.charts.push_back(std::move(ch));
    }
    atlases.push_back(std::move(a));
  }
  std::fclose(f);
  if (!ok) error = path + ": truncated or not a chart file";
  return ok;
}

/// Every chart of every atlas of `path`, in file order; false (and `error`) as readChartFile.
inline bool readAllCharts(const std::string& path, std::vector<Chart>& all, std::string& error) {
  std::vector<ChartAtlas> atlases;
  if (!readChartFile(path, atlases, error)) return false;
  all.clear();
  for (const auto& a : atlases) all.insert(all.end(), a.charts.begin(), a.charts.end());
  return true;
}

}  // namespace citylod::pack::bench

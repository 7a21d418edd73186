#include "engine/inspect.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "engine/core/mesh.h"
#include "stages/ingest/ingest.h"
#include "stages/ingest/osgb/osgb_reader.h"
#include "tools/cracks/cracks.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod {

namespace {

struct LevelStats {
  std::uint64_t nodes = 0, triangles = 0, texels = 0, bytes = 0;
};

std::vector<std::uint8_t> readAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::vector<std::uint8_t>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::uint32_t le32(const std::uint8_t* p) { return p[0] | (p[1] << 8) | (p[2] << 16) | (std::uint32_t(p[3]) << 24); }

/// Width x height from a JPEG's SOF or a PNG's IHDR (0 if neither).
std::uint64_t imageTexels(const std::uint8_t* d, std::size_t n) {
  if (n > 24 && std::memcmp(d, "\x89PNG", 4) == 0)
    return std::uint64_t((d[16] << 24) | (d[17] << 16) | (d[18] << 8) | d[19]) *
           std::uint64_t((d[20] << 24) | (d[21] << 16) | (d[22] << 8) | d[23]);
  if (n < 4 || d[0] != 0xFF || d[1] != 0xD8) return 0;
  std::size_t i = 2;
  while (i + 9 < n) {
    if (d[i] != 0xFF) return 0;
    const std::uint8_t marker = d[i + 1];
    const std::size_t len = (d[i + 2] << 8) | d[i + 3];
    if ((marker >= 0xC0 && marker <= 0xCF) && marker != 0xC4 && marker != 0xC8 && marker != 0xCC)
      return std::uint64_t((d[i + 5] << 8) | d[i + 6]) * std::uint64_t((d[i + 7] << 8) | d[i + 8]);
    i += 2 + len;
  }
  return 0;
}

/// Triangles and texels of a glb or b3dm, from its JSON chunk and image bytes.
void glbStats(const std::vector<std::uint8_t>& file, LevelStats& s) {
  std::size_t off = 0;
  if (file.size() >= 28 && std::memcmp(file.data(), "b3dm", 4) == 0)
    off = 28 + le32(&file[12]) + le32(&file[16]) + le32(&file[20]) + le32(&file[24]);
  if (file.size() < off + 20 || std::memcmp(&file[off], "glTF", 4) != 0) return;
  const std::uint32_t jsonLen = le32(&file[off + 12]);
  if (off + 20 + jsonLen > file.size()) return;
  const json j = json::parse(file.begin() + std::ptrdiff_t(off + 20), file.begin() + std::ptrdiff_t(off + 20 + jsonLen),
                             nullptr, false);
  if (j.is_discarded()) return;
  const std::size_t binOff = off + 20 + jsonLen + 8;
  for (const auto& mesh : j.value("meshes", json::array()))
    for (const auto& prim : mesh.value("primitives", json::array())) {
      if (prim.contains("indices")) {
        const auto idx = prim["indices"].get<std::size_t>();
        s.triangles += j["accessors"][idx].value("count", 0ull) / 3;
      } else if (prim.contains("attributes") && prim["attributes"].contains("POSITION")) {
        s.triangles += j["accessors"][prim["attributes"]["POSITION"].get<std::size_t>()].value("count", 0ull) / 3;
      }
    }
  for (const auto& img : j.value("images", json::array())) {
    if (!img.contains("bufferView")) continue;
    const auto& bv = j["bufferViews"][img["bufferView"].get<std::size_t>()];
    const std::size_t o = binOff + bv.value("byteOffset", 0ull), len = bv.value("byteLength", 0ull);
    if (o + len <= file.size()) s.texels += imageTexels(&file[o], len);
  }
}

void walkTileset(const json& tile, const fs::path& base, int depth, std::map<int, LevelStats>& levels) {
  LevelStats& s = levels[depth];
  ++s.nodes;
  std::string uri;
  if (tile.contains("content")) uri = tile["content"].value("uri", tile["content"].value("url", ""));
  if (!uri.empty()) {
    const fs::path p = base / uri;
    if (p.extension() == ".json") {
      std::ifstream in(p);
      const json sub = json::parse(in, nullptr, false);
      if (!sub.is_discarded() && sub.contains("root")) walkTileset(sub["root"], p.parent_path(), depth, levels);
    } else {
      const auto bytes = readAll(p);
      s.bytes += bytes.size();
      glbStats(bytes, s);
    }
  }
  for (const auto& c : tile.value("children", json::array())) walkTileset(c, base, depth + 1, levels);
}

InspectReport render(const std::string& kind, const std::string& path, const std::map<int, LevelStats>& levels,
                     const std::string& levelName) {
  InspectReport r;
  r.json = {{"kind", kind}, {"path", path}, {"levels", json::array()}};
  std::ostringstream o;
  o << kind << " " << path << "\n";
  char line[200];
  std::snprintf(line, sizeof line, "%-8s %8s %12s %14s %14s\n", levelName.c_str(), "nodes", "triangles", "texels", "bytes");
  o << line;
  LevelStats total;
  for (const auto& [l, s] : levels) {
    std::snprintf(line, sizeof line, "%-8d %8llu %12llu %14llu %14llu\n", l, (unsigned long long)s.nodes,
                  (unsigned long long)s.triangles, (unsigned long long)s.texels, (unsigned long long)s.bytes);
    o << line;
    r.json["levels"].push_back({{"level", l}, {"nodes", s.nodes}, {"triangles", s.triangles}, {"texels", s.texels},
                                {"bytes", s.bytes}});
    total.nodes += s.nodes;
    total.triangles += s.triangles;
    total.texels += s.texels;
    total.bytes += s.bytes;
  }
  std::snprintf(line, sizeof line, "%-8s %8llu %12llu %14llu %14llu\n", "all", (unsigned long long)total.nodes,
                (unsigned long long)total.triangles, (unsigned long long)total.texels, (unsigned long long)total.bytes);
  o << line;
  r.text = o.str();
  return r;
}

/// Geometric-error honesty per node (tools/cracks' check alone), summarized per depth (0 = root).
void checkError(const std::string& tileset, const InspectOptions& options, InspectReport& r) {
  cracks::CracksOptions co;
  co.checkCracks = false;
  co.checkError = true;
  co.errorSamples = options.errorSamples;
  const cracks::CracksReport c = cracks::runCracks(tileset, co);
  std::ostringstream o;
  o << "\ngeometric error: declared vs sampled Hausdorff distance to the leaves below (max of both ways)\n";
  char line[240];
  std::snprintf(line, sizeof line, "%-8s %8s %12s %12s %12s %12s %10s %10s\n", "depth", "nodes", "declared min",
                "declared max", "measured max", "min ratio", "dishonest", "");
  o << line;
  struct Level {
    std::size_t nodes = 0, dishonest = 0;
    double declMin = std::numeric_limits<double>::infinity(), declMax = 0, measMax = 0;
    double ratioMin = std::numeric_limits<double>::infinity();  // declared / measured
  };
  std::map<int, Level> lv;
  for (const auto& e : c.errors) {
    Level& l = lv[e.depth - 1];
    ++l.nodes;
    l.dishonest += e.flagged ? 1 : 0;
    l.declMin = std::min(l.declMin, e.declared);
    l.declMax = std::max(l.declMax, e.declared);
    l.measMax = std::max(l.measMax, e.measured());
    if (e.measured() > 0) l.ratioMin = std::min(l.ratioMin, e.declared / e.measured());
  }
  json levelsJ = json::array();
  for (const auto& [d, l] : lv) {
    std::snprintf(line, sizeof line, "%-8d %8zu %12.4g %12.4g %12.4g %12.4g %10zu\n", d, l.nodes, l.declMin, l.declMax,
                  l.measMax, std::isfinite(l.ratioMin) ? l.ratioMin : 0.0, l.dishonest);
    o << line;
    levelsJ.push_back({{"depth", d}, {"nodes", l.nodes}, {"declaredMin", l.declMin}, {"declaredMax", l.declMax},
                       {"measuredMax", l.measMax},
                       {"minDeclaredOverMeasured", std::isfinite(l.ratioMin) ? json(l.ratioMin) : json(nullptr)},
                       {"dishonest", l.dishonest}});
  }
  for (const auto& e : c.errors)
    if (e.flagged)
      o << "DISHONEST depth " << e.depth - 1 << ": declared " << e.declared << " m < measured " << e.measured()
        << " m (node->leaves " << e.tileToLeaves << " m, leaves->node " << e.leavesToTile << " m): " << e.tile << "\n";
  for (const auto& inc : c.increases)
    o << "INCREASE: child " << inc.child << " declares " << inc.childError << " m > its parent's " << inc.parentError << " m\n";
  const bool ok = c.exitCode == 0 && c.errorOk;
  o << c.errors.size() << " nodes measured, " << c.errorFlagged << " dishonest, " << c.errorIncreases
    << " parent->child increases: " << (ok ? "ok" : "FAILED") << "\n";
  r.text += c.diagnostics.summary() + o.str();
  r.json["checkError"] = {{"ok", ok},
                          {"nodes", c.errors.size()},
                          {"dishonest", c.errorFlagged},
                          {"increases", c.errorIncreases},
                          {"samples", options.errorSamples},
                          {"levels", levelsJ},
                          {"report", c.json}};
  r.exitCode = ok ? 0 : 1;
}

}  // namespace

InspectReport inspectAny(const std::string& pathIn, const InspectOptions& options) {
  fs::path path(pathIn);
  if (fs::is_directory(path) && fs::exists(path / "tileset.json")) path /= "tileset.json";
  if (path.extension() == ".json") {
    std::ifstream in(path);
    if (!in) throw std::runtime_error(path.string() + ": cannot open");
    const json ts = json::parse(in, nullptr, false);
    if (ts.is_discarded() || !ts.contains("root")) throw std::runtime_error(path.string() + ": not a tileset.json");
    std::map<int, LevelStats> levels;
    walkTileset(ts["root"], path.parent_path(), 0, levels);
    InspectReport r = render("tileset", path.string(), levels, "depth");
    if (options.checkError) checkError(path.string(), options, r);
    return r;
  }
  if (options.checkError) throw std::runtime_error(path.string() + ": --check-error needs a tileset");
  IngestOptions opt;
  IngestPlan plan = planInput(path.string(), opt);
  if (plan.sources.empty()) throw std::runtime_error(plan.diagnostics.summary());
  std::map<int, LevelStats> levels;
  for (const auto& src : plan.sources) {
    if (plan.format == "osgb") {
      Diagnostics d;
      const fs::path tileDir = src.files.empty() ? path / "Data" / src.name : fs::path(src.files[0]).parent_path();
      const auto nodes = readOsgbPyramid(src, tileDir.string(), d);
      for (const auto& n : nodes) {
        LevelStats& s = levels[n.lodLevel];
        ++s.nodes;
        s.triangles += n.mesh.triangleCount();
        for (const auto& t : n.mesh.textures) {
          s.texels += std::uint64_t(t.width) * t.height;
        }
        s.bytes += n.mesh.storedBytes();
      }
    } else {
      const IngestResult res = readTile(src, plan, opt);
      LevelStats& s = levels[src.key.level];
      ++s.nodes;
      s.triangles += res.mesh.triangleCount();
      for (const auto& t : res.mesh.textures) s.texels += std::uint64_t(t.width) * t.height;
      s.bytes += src.inputBytes;
    }
  }
  return render("input (" + plan.format + ")", path.string(), levels, plan.format == "osgb" ? "LOD" : "level");
}

}  // namespace citylod

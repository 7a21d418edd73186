#include "engine/inspect.h"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "engine/core/mesh.h"
#include "stages/ingest/ingest.h"
#include "stages/ingest/osgb/osgb_reader.h"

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

}  // namespace

InspectReport inspectAny(const std::string& pathIn) {
  fs::path path(pathIn);
  if (fs::is_directory(path) && fs::exists(path / "tileset.json")) path /= "tileset.json";
  if (path.extension() == ".json") {
    std::ifstream in(path);
    if (!in) throw std::runtime_error(path.string() + ": cannot open");
    const json ts = json::parse(in, nullptr, false);
    if (ts.is_discarded() || !ts.contains("root")) throw std::runtime_error(path.string() + ": not a tileset.json");
    std::map<int, LevelStats> levels;
    walkTileset(ts["root"], path.parent_path(), 0, levels);
    return render("tileset", path.string(), levels, "depth");
  }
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

#include "tools/inspect/inspect.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cctype>
#include <cstring>
#include <limits>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "engine/core/mesh.h"
#include "stages/ingest/ingest.h"
#include "stages/ingest/osgb/osgb_reader.h"
#include "stages/ingest/tiles3d/content.h"
#include "tools/cracks/cracks.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod {

namespace {

struct LevelStats {
  std::uint64_t nodes = 0, triangles = 0, texels = 0, bytes = 0;
  std::uint64_t failed = 0;   ///< contents / tiles the readers reject (no triangles counted)
  std::uint64_t skipped = 0;  ///< tileset contents that are not mesh input (.pnts, .i3dm, .cmpt)
};

/// The options inspect reads with: build's defaults, but no padding fill (it re-encodes
/// textures and changes no triangle).
IngestOptions readOptions() {
  IngestOptions o;
  o.fillPadding = false;
  return o;
}

void addMesh(const Mesh& m, LevelStats& s) {
  s.triangles += m.triangleCount();
  for (const auto& t : m.textures) s.texels += std::uint64_t(t.width) * t.height;
}

bool isMeshContent(const fs::path& p) {
  std::string ext = p.extension().string();
  for (auto& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".b3dm" || ext == ".glb";
}

/// Every tile of a tileset per depth; contents read with the 3D Tiles reader of build
/// (tiles3d::readContentFile): a content it rejects counts as failed, with no triangles.
void walkTileset(const json& tile, const fs::path& base, int depth, std::map<int, LevelStats>& levels,
                 Diagnostics& diags) {
  LevelStats& s = levels[depth];
  ++s.nodes;
  std::string uri;
  if (tile.contains("content") && tile["content"].is_object()) {
    const json& c = tile["content"];
    uri = c.contains("uri") && c["uri"].is_string() ? c["uri"].get<std::string>()
          : c.contains("url") && c["url"].is_string() ? c["url"].get<std::string>()
                                                      : std::string();
  }
  if (!uri.empty()) {
    const fs::path p = base / tiles3d::percentDecode(uri);
    std::error_code ec;
    if (p.extension() == ".json") {
      std::ifstream in(p);
      const json sub = json::parse(in, nullptr, false);
      if (!sub.is_discarded() && sub.contains("root")) walkTileset(sub["root"], p.parent_path(), depth, levels, diags);
      else {
        ++s.failed;
        diags.error(p.string(), "external tileset cannot be read");
      }
    } else if (!isMeshContent(p)) {
      ++s.skipped;  // .pnts, .i3dm, .cmpt: not mesh input (build skips them too)
    } else {
      s.bytes += fs::is_regular_file(p, ec) ? fs::file_size(p, ec) : 0;
      Mesh m;
      Diagnostics d;
      if (tiles3d::readContentFile(p.string(), tiles3d::ContentPlacement{}, readOptions(), m, d)) {
        addMesh(m, s);
      } else {
        ++s.failed;
        for (const auto& it : d.items)
          if (it.severity == Severity::Error) diags.error(it.file, it.message);
      }
    }
  }
  if (tile.contains("children") && tile["children"].is_array())
    for (const auto& c : tile["children"]) walkTileset(c, base, depth + 1, levels, diags);
}

/// What `citylod build` ingests from `path`: planInput and readTile of every input tile, as the
/// ingest stage does (repairs included; padding fill left out: it changes no triangle).
json ingestSummary(const std::string& path, std::map<int, LevelStats>* perLevel, std::string& text) {
  IngestOptions opt = readOptions();
  IngestPlan plan = planInput(path, opt);
  Diagnostics planDiags = plan.diagnostics;
  if (plan.sources.empty() && plan.format == "osgb" && plan.metadataFile.empty()) {
    // No georeference (build stops and asks for --srs / --origin): count the tiles all the same.
    opt.georef.origin = std::array<double, 3>{0, 0, 0};
    plan = planInput(path, opt);
  }
  json j = {{"format", plan.format}, {"tiles", plan.sources.size()}, {"read", 0}, {"failed", 0}, {"triangles", 0},
            {"texels", 0}, {"failures", json::array()}, {"planErrors", json::array()},
            {"georeferenced", plan.georef.valid}};
  for (const auto& d : planDiags.items)
    if (d.severity == Severity::Error) j["planErrors"].push_back(d.file + ": " + d.message);
  std::uint64_t tris = 0, texels = 0, read = 0, failed = 0;
  for (const auto& src : plan.sources) {
    const IngestResult res = readTile(src, plan, opt);
    if (res.diagnostics.hasErrors()) {
      ++failed;
      for (const auto& d : res.diagnostics.items)
        if (d.severity == Severity::Error && j["failures"].size() < 20)
          j["failures"].push_back({{"tile", src.name}, {"file", d.file}, {"message", d.message}});
    } else {
      ++read;
    }
    LevelStats one;
    addMesh(res.mesh, one);
    tris += one.triangles;
    texels += one.texels;
    if (perLevel) {
      LevelStats& s = (*perLevel)[src.key.level];
      ++s.nodes;
      s.triangles += one.triangles;
      s.texels += one.texels;
      s.bytes += src.inputBytes;
      if (res.diagnostics.hasErrors()) ++s.failed;
    }
  }
  j["read"] = read;
  j["failed"] = failed;
  j["triangles"] = tris;
  j["texels"] = texels;
  std::ostringstream o;
  o << "as build reads it: " << plan.sources.size() << " input tiles (" << plan.format << "), " << read << " read, "
    << failed << " failed, " << tris << " triangles, " << texels << " texels\n";
  for (const auto& f : j["failures"])
    o << "  failed " << f["tile"].get<std::string>() << ": " << f["file"].get<std::string>() << ": "
      << f["message"].get<std::string>() << "\n";
  for (const auto& e : j["planErrors"]) o << "  build would stop: " << e.get<std::string>() << "\n";
  text = o.str();
  return j;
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
                                {"bytes", s.bytes}, {"failed", s.failed}, {"skipped", s.skipped}});
    if (s.failed || s.skipped) {
      std::snprintf(line, sizeof line, "         (%llu contents failed to read, %llu not mesh content)\n",
                    (unsigned long long)s.failed, (unsigned long long)s.skipped);
      o << line;
    }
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
  std::string ingestText;
  if (path.extension() == ".json") {
    std::ifstream in(path);
    if (!in) throw std::runtime_error(path.string() + ": cannot open");
    const json ts = json::parse(in, nullptr, false);
    if (ts.is_discarded() || !ts.contains("root")) throw std::runtime_error(path.string() + ": not a tileset.json");
    std::map<int, LevelStats> levels;
    Diagnostics diags;
    walkTileset(ts["root"], path.parent_path(), 0, levels, diags);
    InspectReport r = render("tileset", path.string(), levels, "depth");
    r.json["ingest"] = ingestSummary(path.string(), nullptr, ingestText);
    r.text += ingestText;
    if (!diags.items.empty()) r.text += diags.summary();
    if (options.checkError) checkError(path.string(), options, r);
    return r;
  }
  if (options.checkError) throw std::runtime_error(path.string() + ": --check-error needs a tileset");
  std::map<int, LevelStats> levels;
  const json ingest = ingestSummary(path.string(), &levels, ingestText);
  if (ingest["tiles"].get<std::size_t>() == 0) {
    Diagnostics d = planInput(path.string(), readOptions()).diagnostics;
    throw std::runtime_error(d.summary());
  }
  const std::string format = ingest["format"].get<std::string>();
  if (format == "osgb") {
    // The production's own pyramid, per LOD level (the finest level present is what build reads).
    IngestOptions o = readOptions();
    o.georef.origin = std::array<double, 3>{0, 0, 0};  // placement only: the georeference does not matter here
    const IngestPlan plan = planInput(path.string(), o);
    levels.clear();
    for (const auto& src : plan.sources) {
      Diagnostics d;
      const fs::path tileDir = fs::path(src.files.front()).parent_path();
      for (const auto& n : readOsgbPyramid(src, tileDir.string(), d)) {
        if (n.file.empty()) continue;  // the empty root over a folder without <tile>.osgb
        LevelStats& s = levels[n.lodLevel];
        ++s.nodes;
        addMesh(n.mesh, s);
        s.bytes += n.mesh.storedBytes();
      }
    }
  }
  InspectReport r = render("input (" + format + ")", path.string(), levels, format == "osgb" ? "LOD" : "level");
  r.json["ingest"] = ingest;
  r.text += ingestText;
  return r;
}

}  // namespace citylod

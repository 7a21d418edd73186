// tileset.json traversal after the OGC 3D Tiles 1.0 / 1.1 specification: tile transforms
// multiply from the root down, content.uri (1.1, also content.url of pre-1.0 writers and the
// 1.1 `contents` array) resolves against the tileset file that names it, a .json content is
// an external tileset whose root becomes the tile's child, glTF content is Y-up unless
// asset.gltfUpAxis says otherwise (as CesiumJS, cesium-native and 3DTilesRendererJS read it).
#include "stages/ingest/tiles3d/tileset.h"
#include "stages/ingest/tiles3d/content.h"
#include "stages/ingest/tiles3d/quirks.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

namespace fs = std::filesystem;
using nlohmann::json;

namespace citylod::tiles3d {

namespace {

constexpr int kMaxDepth = 128;        // tile nesting guard (external tilesets included)
constexpr double kEcefRadius = 6.0e6;  // a point this far from the frame origin is taken as ECEF

// X-up glTF to Z-up (CesiumJS Axis.X_UP_TO_Z_UP: rotation of -90 degrees about Y).
constexpr Mat4 kXUpToZUp{0, 0, 1, 0, 0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 0, 1};

bool readNumbers(const json& j, std::size_t n, double* out) {
  if (!j.is_array() || j.size() != n) return false;
  for (std::size_t i = 0; i < n; ++i) {
    if (!j[i].is_number()) return false;
    out[i] = j[i].get<double>();
    if (!std::isfinite(out[i])) return false;
  }
  return true;
}

std::string lowerExtension(const std::string& uri) {
  std::string e = fs::path(uri).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e;
}

struct Walker {
  Tileset& out;
  fs::path rootDir;
  std::vector<std::string> tilesetStack;  // cycle guard for external tilesets
  std::map<std::string, QuirkLog> quirks{};  // per tileset file, flushed by loadTileset

  // One warning per kind of quirk on each tileset file.
  void flushQuirks() {
    for (auto& [file, log] : quirks) log.flush(out.diagnostics, file);
    quirks.clear();
  }

  // Parses one tileset file; on success `doc` holds it.
  bool parseFile(const fs::path& file, json& doc) {
    std::ifstream in(file, std::ios::binary);
    if (!in) {
      out.diagnostics.error(file.string(), "cannot open tileset");
      return false;
    }
    doc = json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (doc.is_discarded() || !doc.is_object()) {
      out.diagnostics.error(file.string(), "not a valid tileset JSON document");
      return false;
    }
    if (!doc.contains("root") || !doc["root"].is_object()) {
      out.diagnostics.error(file.string(), "tileset has no root tile");
      return false;
    }
    return true;
  }

  static Mat4 upFixOf(const json& doc, const std::string& file, Diagnostics& diags) {
    const auto a = doc.find("asset");
    if (a == doc.end() || !a->is_object()) return kYUpToZUp;
    const auto u = a->find("gltfUpAxis");
    if (u == a->end()) return kYUpToZUp;
    const std::string s = u->is_string() ? u->get<std::string>() : std::string();
    if (s == "Y" || s == "y") return kYUpToZUp;
    if (s == "Z" || s == "z") return kIdentity;
    if (s == "X" || s == "x") return kXUpToZUp;
    diags.warning(file, "unknown asset.gltfUpAxis '" + s + "', assuming Y");
    return kYUpToZUp;
  }

  static BoundingVolume volumeOf(const json& tile) {
    BoundingVolume v;
    const auto bv = tile.find("boundingVolume");
    if (bv == tile.end() || !bv->is_object()) return v;
    struct K { const char* key; BoundingVolume::Kind kind; std::size_t n; };
    for (const K& k : {K{"box", BoundingVolume::Kind::Box, 12}, K{"region", BoundingVolume::Kind::Region, 6},
                       K{"sphere", BoundingVolume::Kind::Sphere, 4}}) {
      const auto it = bv->find(k.key);
      if (it == bv->end()) continue;
      std::vector<double> vals(k.n);
      if (readNumbers(*it, k.n, vals.data())) {
        v.kind = k.kind;
        v.values = std::move(vals);
        return v;
      }
    }
    return v;
  }

  // Walks `tile` (at JSON path `where` of `file`: "root", "root.children[3]"); returns the
  // number of leaves emitted in its subtree.
  std::size_t walk(const json& tile, const Mat4& parentFromRoot, const Mat4& upFix, const fs::path& file,
                   const std::string& inheritedRefine, int depth, const std::string& where = "root") {
    QuirkLog& q = quirks[file.string()];
    if (depth > kMaxDepth) {
      out.diagnostics.error(file.string(), "tiles nested deeper than " + std::to_string(kMaxDepth));
      return 0;
    }
    Mat4 m = parentFromRoot;
    if (const auto t = tile.find("transform"); t != tile.end()) {
      Mat4 local;
      if (readNumbers(*t, 16, local.data()))
        m = mul(parentFromRoot, local);
      else
        out.diagnostics.warning(file.string(), "tile transform is not 16 finite numbers; ignored");
    }
    // refine: inherited when absent (allowed below a tileset's root, where the specification
    // requires it: the top root then reads as REPLACE, an external tileset's root as the tile
    // that refers to it); "add" / "replace" in lower case are read as meant.
    std::string refine = inheritedRefine;
    if (const auto r = tile.find("refine"); r != tile.end()) {
      std::string v = r->is_string() ? r->get<std::string>() : std::string();
      std::transform(v.begin(), v.end(), v.begin(), [](unsigned char c) { return char(std::toupper(c)); });
      if (v == "ADD" || v == "REPLACE")
        refine = v;
      else
        q.note("refine_invalid", "refine",
               "tile " + where + " has refine " + r->dump() + ", neither \"ADD\" nor \"REPLACE\"; read as " + refine);
    } else if (where == "root") {
      q.note("refine_missing", "refine",
             "root tile has no refine (the specification requires it on a tileset's root); read as " + refine);
    }

    // Contents: 1.0 `content` (uri, or url in pre-1.0 writers), 1.1 `contents`.
    std::vector<std::string> uris;
    auto takeContent = [&](const json& c) {
      if (!c.is_object()) return;
      if (const auto u = c.find("uri"); u != c.end() && u->is_string()) {
        uris.push_back(u->get<std::string>());
        return;
      }
      if (const auto u = c.find("url"); u != c.end() && u->is_string()) {  // 3D Tiles 1.0 pre-release
        q.note("content_url", "url",
               "tile " + where + " names its content with 'url' (3D Tiles pre-1.0) instead of 'uri'; read as the uri");
        uris.push_back(u->get<std::string>());
        return;
      }
      out.diagnostics.warning(file.string(), "tile " + where + " content without a uri; ignored");
    };
    if (const auto c = tile.find("content"); c != tile.end()) takeContent(*c);
    if (const auto cs = tile.find("contents"); cs != tile.end() && cs->is_array())
      for (const auto& c : *cs) takeContent(c);

    std::size_t below = 0;
    std::vector<fs::path> meshContents;
    for (const auto& raw : uris) {
      const std::string uri = percentDecode(raw);
      if (uri.find("://") != std::string::npos || uri.rfind("data:", 0) == 0) {
        out.diagnostics.warning(file.string(), "content '" + raw + "' is not a local file; ignored");
        continue;
      }
      const fs::path p = (file.parent_path() / uri).lexically_normal();
      const std::string ext = lowerExtension(uri);
      if (ext == ".json") {
        below += walkExternal(p, m, depth + 1, refine);
      } else if (ext == ".b3dm" || ext == ".glb") {
        meshContents.push_back(p);
      } else if (ext == ".pnts") {
        q.note("point_cloud_content", ".pnts",
               "tile " + where + " content '" + raw + "' is a point cloud (pnts), not mesh input; skipped");
      } else {
        q.note("unsupported_content", ext.empty() ? "(no extension)" : ext,
               "tile " + where + " content '" + raw + "' (" + (ext.empty() ? std::string("no extension") : ext) +
                   ") is not b3dm or glb mesh input; skipped");
      }
    }
    if (const auto ch = tile.find("children"); ch != tile.end() && ch->is_array()) {
      if (ch->empty())
        q.note("empty_children", "children",
               "tile " + where + " has an empty children array (the specification wants it absent or non-empty); "
               "read as a tile without children");
      for (std::size_t i = 0; i < ch->size(); ++i)
        if ((*ch)[i].is_object())
          below += walk((*ch)[i], m, upFix, file, refine, depth + 1, where + ".children[" + std::to_string(i) + "]");
    }

    // The finest geometry: leaves; with ADD refinement a tile's own content stays visible
    // under its children, so it is input too; a tile whose subtree holds no mesh content
    // is the finest there is for its region.
    if (meshContents.empty() || (below > 0 && refine != "ADD")) return below;
    const BoundingVolume vol = volumeOf(tile);
    if (vol.kind == BoundingVolume::Kind::None)
      out.diagnostics.warning(file.string(), "tile with content '" + meshContents.front().filename().string() +
                                                 "' has no valid boundingVolume; placed by the tileset's bounds");
    for (const auto& p : meshContents) {
      Leaf leaf;
      leaf.path = p.string();
      leaf.name = p.lexically_relative(rootDir).generic_string();
      if (leaf.name.empty() || leaf.name.rfind("..", 0) == 0) leaf.name = p.generic_string();
      leaf.tilesetFromTile = m;
      leaf.gltfUpFix = upFix;
      leaf.volume = vol;
      leaf.depth = depth;
      out.leaves.push_back(std::move(leaf));
    }
    return below + meshContents.size();
  }

  // An external tileset: its root inherits the referring tile's refine when it has none.
  std::size_t walkExternal(const fs::path& file, const Mat4& parentFromRoot, int depth, const std::string& refine) {
    const std::string key = file.string();
    if (std::find(tilesetStack.begin(), tilesetStack.end(), key) != tilesetStack.end()) {
      out.diagnostics.error(key, "external tileset refers back to itself (cycle)");
      return 0;
    }
    json doc;
    if (!parseFile(file, doc)) return 0;
    tilesetStack.push_back(key);
    const std::size_t n = walk(doc["root"], parentFromRoot, upFixOf(doc, key, out.diagnostics), file, refine, depth);
    tilesetStack.pop_back();
    return n;
  }
};

// Rough centre of a volume in the root tileset frame (regions in ECEF).
bool volumeCenter(const BoundingVolume& v, const Mat4& tilesetFromTile, std::array<double, 3>& c) {
  switch (v.kind) {
    case BoundingVolume::Kind::Box:
    case BoundingVolume::Kind::Sphere: c = transformPoint(tilesetFromTile, v.values.data()); return true;
    case BoundingVolume::Kind::Region:
      c = geodeticToEcef((v.values[0] + v.values[2]) / 2, (v.values[1] + v.values[3]) / 2,
                         (v.values[4] + v.values[5]) / 2);
      return true;
    default: return false;
  }
}

double norm3(const std::array<double, 3>& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

double medianOf(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

}  // namespace

std::array<double, 3> geodeticToEcef(double lon, double lat, double h) {
  constexpr double a = 6378137.0, f = 1.0 / 298.257223563, e2 = f * (2 - f);
  const double sp = std::sin(lat), cp = std::cos(lat);
  const double n = a / std::sqrt(1 - e2 * sp * sp);
  return {(n + h) * cp * std::cos(lon), (n + h) * cp * std::sin(lon), (n * (1 - e2) + h) * sp};
}

void ecefToGeodetic(const double* p, double& lonDeg, double& latDeg, double& height) {
  constexpr double a = 6378137.0, f = 1.0 / 298.257223563, e2 = f * (2 - f);
  const double r = std::hypot(p[0], p[1]);
  const double lon = std::atan2(p[1], p[0]);
  double lat = std::atan2(p[2], r * (1 - e2));
  double h = 0;
  for (int i = 0; i < 10; ++i) {  // fixed-point iteration, converges to < 1e-9 rad in a few steps
    const double sp = std::sin(lat);
    const double n = a / std::sqrt(1 - e2 * sp * sp);
    h = r / std::max(std::cos(lat), 1e-12) - n;
    lat = std::atan2(p[2], r * (1 - e2 * n / (n + h)));
  }
  lonDeg = lon * 180.0 / M_PI;
  latDeg = lat * 180.0 / M_PI;
  height = h;
}

Box3 volumeBounds(const BoundingVolume& v, const Mat4& frameFromTile, const Mat4& frameFromEcef) {
  Box3 b;
  const auto& x = v.values;
  switch (v.kind) {
    case BoundingVolume::Kind::Box: {
      const auto c = transformPoint(frameFromTile, x.data());
      std::array<double, 3> ext{0, 0, 0};
      for (int i = 0; i < 3; ++i) {
        const auto a = transformVector(frameFromTile, &x[std::size_t(3 + 3 * i)]);
        for (int k = 0; k < 3; ++k) ext[std::size_t(k)] += std::abs(a[std::size_t(k)]);
      }
      for (int k = 0; k < 3; ++k) {
        b.min[std::size_t(k)] = c[std::size_t(k)] - ext[std::size_t(k)];
        b.max[std::size_t(k)] = c[std::size_t(k)] + ext[std::size_t(k)];
      }
      break;
    }
    case BoundingVolume::Kind::Sphere: {
      const auto c = transformPoint(frameFromTile, x.data());
      double s = 0;
      for (int col = 0; col < 3; ++col) {
        const double* m = &frameFromTile[std::size_t(4 * col)];
        s = std::max(s, std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]));
      }
      const double r = std::abs(x[3]) * s;
      for (int k = 0; k < 3; ++k) {
        b.min[std::size_t(k)] = c[std::size_t(k)] - r;
        b.max[std::size_t(k)] = c[std::size_t(k)] + r;
      }
      break;
    }
    case BoundingVolume::Kind::Region: {
      // Sample the region's corners, edge midpoints and centre at both heights; over a tile
      // (kilometres) the ellipsoid's bulge between samples is far below a metre.
      double west = x[0], east = x[2];
      if (east < west) east += 2 * M_PI;  // crosses the antimeridian
      for (int i = 0; i <= 4; ++i)
        for (int j = 0; j <= 4; ++j)
          for (double h : {x[4], x[5]}) {
            const auto e = geodeticToEcef(west + (east - west) * i / 4.0, x[1] + (x[3] - x[1]) * j / 4.0, h);
            const auto p = transformPoint(frameFromEcef, e.data());
            b.extend(p.data());
          }
      break;
    }
    default: break;
  }
  return b;
}

Tileset loadTileset(const std::string& pathIn) {
  Tileset out;
  std::error_code ec;
  fs::path file = fs::absolute(fs::path(pathIn), ec).lexically_normal();
  if (fs::is_directory(file, ec)) file /= "tileset.json";
  out.tilesetPath = file.string();
  Walker w{out, file.parent_path(), {file.string()}};
  json doc;
  if (!w.parseFile(file, doc)) return out;
  if (const auto a = doc.find("asset"); a == doc.end() || !a->is_object() || !a->contains("version"))
    out.diagnostics.warning(file.string(), "tileset has no asset.version");
  const json& root = doc["root"];
  w.walk(root, kIdentity, Walker::upFixOf(doc, file.string(), out.diagnostics), file, "REPLACE", 0);
  w.flushQuirks();
  if (out.diagnostics.hasErrors()) return out;
  if (out.leaves.empty()) {
    out.diagnostics.error(file.string(), "tileset has no b3dm or glb leaf content");
    return out;
  }

  // Georeference: the root transform's translation, else the root volume's centre, in ECEF.
  Mat4 rootTransform = kIdentity;
  if (const auto t = root.find("transform"); t != root.end()) readNumbers(*t, 16, rootTransform.data());
  std::array<double, 3> origin{rootTransform[12], rootTransform[13], rootTransform[14]};
  bool ecef = norm3(origin) > kEcefRadius;
  if (!ecef) {
    const BoundingVolume rv = Walker::volumeOf(root);
    std::array<double, 3> c{};
    if (volumeCenter(rv, rootTransform, c) && norm3(c) > kEcefRadius) {
      origin = c;
      ecef = true;
    }
  }
  if (ecef) {
    Georeference& g = out.georef;
    g.valid = true;
    g.srs = "EPSG:4978";
    ecefToGeodetic(origin.data(), g.longitudeDeg, g.latitudeDeg, g.height);
    g.ecefFromLocal = enuToEcef(g.longitudeDeg, g.latitudeDeg, g.height);
    out.datasetFromTileset = rigidInverse(g.ecefFromLocal);
  } else {
    // A local tileset: its frame is Z-up by the specification, but writers for Y-up viewers
    // (JPL landform for 3DTilesRendererJS/three.js) tile the ground in X-Z and leave Y as height.
    // The axis the tiling never splits is the up axis: each leaf spans (nearly) all of it.
    Box3 all;
    std::vector<Box3> local;
    for (const auto& l : out.leaves) {
      local.push_back(volumeBounds(l.volume, l.tilesetFromTile, kIdentity));
      all.extend(local.back());
    }
    if (out.leaves.size() >= 4 && !all.empty()) {
      std::array<std::vector<double>, 3> share;
      for (const auto& b : local) {
        if (b.empty()) continue;
        for (std::size_t k = 0; k < 3; ++k)
          share[k].push_back((b.max[k] - b.min[k]) / std::max(all.max[k] - all.min[k], 1e-9));
      }
      const double sx = medianOf(share[0]), sy = medianOf(share[1]), sz = medianOf(share[2]);
      if (sy > 0.5 && sy > 4 * sx && sy > 4 * sz) {
        out.tilesetYUp = true;
        out.datasetFromTileset = kYUpToZUp;  // (x, y, z) -> (x, -z, y): +Y becomes up
        out.diagnostics.info(file.string(),
                             "local tileset is tiled in X-Z with +Y as height; dataset frame = (x, -z, y) of the "
                             "tileset frame");
      }
    }
  }
  for (auto& l : out.leaves) {
    l.bounds = volumeBounds(l.volume, mul(out.datasetFromTileset, l.tilesetFromTile), out.datasetFromTileset);
  }
  return out;
}

}  // namespace citylod::tiles3d

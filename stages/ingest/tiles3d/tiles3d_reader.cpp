// 3D Tiles input reader: the leaf b3dm/glb contents of a tileset are the input tiles.
//
// Frames. A content's vertices go glTF -> tile frame (RTC_CENTER, asset.gltfUpAxis: Y by
// default, "Z" means the glTF is already in the tile frame and is not turned) -> root tileset
// frame (tile transforms multiplied from the root down) -> dataset frame:
//  - georeferenced tileset (root transform translation, or else the root bounding volume
//    centre, more than 6,000 km from the origin, i.e. in ECEF): ENU at that point;
//  - local tileset: the tileset frame itself, except that a tileset tiled in X-Z with +Y as
//    height (writers for Y-up viewers, e.g. JPL landform for 3DTilesRendererJS) is turned
//    (x, y, z) -> (x, -z, y) so that the dataset frame is Z-up and the quadtree runs over the
//    ground (tileset.cpp tells the up axis from which axis the leaves never split).
//
// Placement. Leaves get keys from placeBoundedTiles over their bounding volumes in the dataset
// frame (one level), then any keys that still coincide move to the nearest free cell.
//
// Per-tile transform. files[0] is the content file; files[1] is not a file but
// "3dtiles-placement:" + JSON {"datasetFromTile":[16], "gltfUpFix":[16]} (column-major), so a
// tile reads without re-parsing the tileset. A record with files[0] only is resolved by
// walking plan.root again (slow on large tilesets, but correct).
#include "stages/ingest/tiles3d/tiles3d_reader.h"

#include <filesystem>
#include <set>

#include <nlohmann/json.hpp>

#include "stages/ingest/tile_grid.h"
#include "stages/ingest/tiles3d/content.h"
#include "stages/ingest/tiles3d/tileset.h"

namespace citylod {

namespace {

constexpr const char* kPlacementPrefix = "3dtiles-placement:";

std::string encodePlacement(const tiles3d::ContentPlacement& p) {
  nlohmann::json j;
  j["datasetFromTile"] = p.datasetFromTile;
  j["gltfUpFix"] = p.gltfUpFix;
  return kPlacementPrefix + j.dump();
}

bool decodePlacement(const std::string& s, tiles3d::ContentPlacement& p) {
  const std::string prefix = kPlacementPrefix;
  if (s.compare(0, prefix.size(), prefix) != 0) return false;
  const auto j = nlohmann::json::parse(s.substr(prefix.size()), nullptr, false);
  if (j.is_discarded() || !j.is_object()) return false;
  for (auto [key, m] : {std::pair{"datasetFromTile", &p.datasetFromTile}, std::pair{"gltfUpFix", &p.gltfUpFix}}) {
    const auto it = j.find(key);
    if (it == j.end() || !it->is_array() || it->size() != 16) return false;
    for (std::size_t i = 0; i < 16; ++i) {
      if (!(*it)[i].is_number()) return false;
      (*m)[i] = (*it)[i].get<double>();
    }
  }
  return allFinite(p.datasetFromTile) && allFinite(p.gltfUpFix);
}

// Moves keys that share a cell to the nearest free cell of the same level (rings of growing
// Chebyshev radius, scanned in a fixed order), going one level deeper when the level is full.
void makeKeysUnique(QuadtreeFrame& frame, std::vector<TileKey>& keys) {
  for (;;) {
    const std::int64_t n = std::int64_t(1) << frame.leafLevel;
    std::set<std::pair<std::uint32_t, std::uint32_t>> used;
    bool full = false;
    for (auto& k : keys) {
      if (used.insert({k.x, k.y}).second) continue;
      bool placed = false;
      for (std::int64_t r = 1; r < n && !placed; ++r)
        for (std::int64_t dy = -r; dy <= r && !placed; ++dy)
          for (std::int64_t dx = -r; dx <= r && !placed; ++dx) {
            if (std::max(std::abs(dx), std::abs(dy)) != r) continue;
            const std::int64_t x = std::int64_t(k.x) + dx, y = std::int64_t(k.y) + dy;
            if (x < 0 || y < 0 || x >= n || y >= n) continue;
            if (used.insert({std::uint32_t(x), std::uint32_t(y)}).second) {
              k.x = std::uint32_t(x);
              k.y = std::uint32_t(y);
              placed = true;
            }
          }
      if (!placed) {
        full = true;
        break;
      }
    }
    if (!full || frame.leafLevel >= TileKey::kMaxLevel) return;
    ++frame.leafLevel;
    for (auto& k : keys) k = {std::uint8_t(frame.leafLevel), k.x * 2, k.y * 2};
  }
}

}  // namespace

IngestPlan planTiles3d(const std::string& root, const IngestOptions&) {
  IngestPlan plan;
  plan.format = "3dtiles";
  tiles3d::Tileset ts = tiles3d::loadTileset(root);
  plan.root = ts.tilesetPath;
  plan.diagnostics.merge(ts.diagnostics);
  if (ts.diagnostics.hasErrors()) return plan;
  plan.georef = ts.georef;

  std::vector<Box3> bounds;
  for (const auto& l : ts.leaves) bounds.push_back(l.bounds);
  std::vector<TileKey> keys;
  plan.frame = placeBoundedTiles(bounds, keys);
  makeKeysUnique(plan.frame, keys);

  for (std::size_t i = 0; i < ts.leaves.size(); ++i) {
    const auto& l = ts.leaves[i];
    SourceRecord s;
    s.key = keys[i];
    s.name = l.name;
    s.format = "3dtiles";
    tiles3d::ContentPlacement p;
    p.datasetFromTile = mul(ts.datasetFromTileset, l.tilesetFromTile);
    p.gltfUpFix = l.gltfUpFix;
    s.files = {l.path, encodePlacement(p)};
    std::error_code ec;
    const auto size = std::filesystem::file_size(l.path, ec);
    if (ec)
      plan.diagnostics.warning(l.path, "content file named by the tileset is missing: " + ec.message());
    else
      s.inputBytes = size;
    plan.sources.push_back(std::move(s));
  }
  return plan;
}

IngestResult readTiles3dTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options) {
  IngestResult r;
  if (source.files.empty()) {
    r.diagnostics.error(source.name, "3dtiles source without a content file");
    return r;
  }
  const std::string& path = source.files.front();
  tiles3d::ContentPlacement placement;
  bool placed = source.files.size() >= 2 && decodePlacement(source.files[1], placement);
  if (!placed) {
    if (source.files.size() >= 2)
      r.diagnostics.warning(path, "unreadable placement entry; re-reading the tileset " + plan.root);
    const tiles3d::Tileset ts = tiles3d::loadTileset(plan.root);
    for (const auto& l : ts.leaves)
      if (l.path == path) {
        placement.datasetFromTile = mul(ts.datasetFromTileset, l.tilesetFromTile);
        placement.gltfUpFix = l.gltfUpFix;
        placed = true;
        break;
      }
    if (!placed) {
      r.diagnostics.merge(ts.diagnostics);
      r.diagnostics.error(path, "content is not a leaf of the tileset " + plan.root);
      return r;
    }
  }
  if (!tiles3d::readContentFile(path, placement, options, r.mesh, r.diagnostics)) r.mesh = Mesh{};
  return r;
}

}  // namespace citylod

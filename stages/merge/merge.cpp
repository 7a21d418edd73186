// The depth-first merge pass: see merge.h.
#include "stages/merge/merge.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>

#include <nlohmann/json.hpp>

#include "engine/core/record_io.h"

namespace citylod {

std::string validateMergeOptions(const MergeOptions& o) {
  if (!(o.maxRatio > 0) || !std::isfinite(o.maxRatio)) return "max_ratio must be > 0 (above 1: only min_bytes merges)";
  return {};
}

std::uint64_t estimateContentBytes(std::uint64_t textureBytes, std::uint64_t triangles, double bytesPerTriangle) {
  return textureBytes + std::uint64_t(std::llround(double(triangles) * bytesPerTriangle));
}

TreeStats treeStats(const std::vector<std::uint64_t>& bytesPerTile, int levels) {
  TreeStats s;
  s.nodes = bytesPerTile.size();
  s.levels = levels;
  std::vector<std::uint64_t> c;
  for (auto b : bytesPerTile)
    if (b > 0) c.push_back(b);
  s.contents = c.size();
  for (auto b : c) s.bytes += b;
  if (!c.empty()) {
    s.meanBytes = double(s.bytes) / double(c.size());
    std::sort(c.begin(), c.end());
    const std::size_t m = c.size() / 2;
    s.medianBytes = c.size() % 2 ? double(c[m]) : 0.5 * (double(c[m - 1]) + double(c[m]));
  }
  return s;
}

MergePlan planMerge(const std::vector<MergeInput>& nodes, const MergeOptions& options, bool wholeLevels) {
  std::map<TileKey, const MergeInput*> byKey;
  for (const auto& n : nodes) byKey[n.info.key] = &n;
  std::map<TileKey, std::vector<TileKey>> children;
  std::vector<TileKey> roots;
  for (const auto& [key, n] : byKey) {
    if (key.level > 0 && byKey.count(key.parent()))
      children[key.parent()].push_back(key);
    else
      roots.push_back(key);
  }
  for (auto& [k, list] : children) std::sort(list.begin(), list.end(), depthFirstLess);
  std::sort(roots.begin(), roots.end(), depthFirstLess);
  auto kidsOf = [&](const TileKey& k) {
    auto it = children.find(k);
    return it == children.end() ? std::vector<TileKey>{} : it->second;
  };
  auto has = [&](const TileKey& k) { return byKey.at(k)->info.triangles > 0; };
  auto bytesOf = [&](const TileKey& k) { return has(k) ? byKey.at(k)->bytes : std::uint64_t(0); };

  // The output walk. `decide(level, qualifies)` says whether a sibling set whose members sit at
  // store `level` is merged into its output node; `qualifies` is the per-set test (small or barely
  // simpler, and fits).
  using Decide = std::function<bool(int, bool)>;
  auto walk = [&](const Decide& decide) {
    MergePlan plan;
    std::function<void(const TileKey&, std::optional<TileKey>, int)> visit = [&](const TileKey& key,
                                                                               std::optional<TileKey> parent, int depth) {
      const MergeInput& in = *byKey.at(key);
      OutputNode o;
      o.info = in.info;
      o.parent = parent;
      o.depth = depth;
      if (has(key)) {
        o.content = {key};
        o.bytes = in.bytes;
      }
      std::vector<TileKey> kids = kidsOf(key);
      while (options.enabled && !kids.empty()) {
        // Contents with no children of their own (leaves above the deepest level, carried by an
        // earlier merge) have nothing to be replaced by: they stay in the merged content.
        std::vector<TileKey> carried;
        for (const auto& k : o.content)
          if (k != key && kidsOf(k).empty()) carried.push_back(k);
        std::uint64_t childBytes = 0, childTriangles = 0;
        for (const auto& k : kids) childBytes += bytesOf(k);
        for (const auto& k : carried) childBytes += bytesOf(k);
        for (const auto& k : kids) childTriangles += byKey.at(k)->info.triangles;
        for (const auto& k : carried) childTriangles += byKey.at(k)->info.triangles;
        const bool small = childBytes < options.minBytes;
        // The simplification ratio: this level's triangles against the level below.
        const bool barelySimpler = o.info.triangles > 0 && childTriangles > 0 &&
                                   double(o.info.triangles) >= options.maxRatio * double(childTriangles);
        const bool fits = options.maxTileBytes == 0 || childBytes <= options.maxTileBytes;
        if (!decide(kids.front().level, (small || barelySimpler) && fits)) break;
        // The siblings' contents replace this node's; their children become its children.
        ++plan.merges;
        o.content.clear();
        o.bytes = childBytes;
        o.info.triangles = 0;
        o.info.texels = 0;
        o.info.textureCount = 0;
        o.info.contentBounds = Box3{};
        double error = 0;
        std::vector<TileKey> next;
        std::string source;
        std::vector<TileKey> parts = kids;
        parts.insert(parts.end(), carried.begin(), carried.end());
        std::sort(parts.begin(), parts.end(), depthFirstLess);
        for (const auto& k : parts) {
          const NodeInfo& ci = byKey.at(k)->info;
          error = std::max(error, ci.geometricError);
          if (has(k)) {
            o.content.push_back(k);
            o.info.triangles += ci.triangles;
            o.info.texels += ci.texels;
            o.info.textureCount += ci.textureCount;
            o.info.contentBounds.extend(ci.contentBounds);
            source += (source.empty() ? "" : "+") + k.name();
          }
          for (const auto& g : kidsOf(k)) next.push_back(g);
        }
        o.info.geometricError = error;
        o.info.source = source;
        std::sort(next.begin(), next.end(), depthFirstLess);
        kids = std::move(next);
      }
      o.info.childMask = 0;
      plan.nodes.push_back(std::move(o));
      for (const auto& k : kids) visit(k, key, depth + 1);
    };
    for (const auto& r : roots) visit(r, std::nullopt, 0);
    return plan;
  };

  MergePlan plan;
  if (!wholeLevels) {
    plan = walk([](int, bool qualifies) { return qualifies; });
  } else {
    // Level by level from the top: the sibling sets at store level l are merged everywhere or
    // nowhere, given the decisions above them (which form the sets of level l).
    std::map<int, bool> mergesLevel;
    int deepest = 0;
    for (const auto& [key, n] : byKey) deepest = std::max(deepest, int(key.level));
    for (int l = 1; l <= deepest && options.enabled; ++l) {
      bool any = false, all = true;
      walk([&](int level, bool qualifies) {
        if (level < l) return mergesLevel[level];
        if (level == l) any = true, all = all && qualifies;
        return false;
      });
      mergesLevel[l] = any && all;
    }
    plan = walk([&](int level, bool) { return mergesLevel[level]; });
    plan.wholeLevels = options.enabled;
  }
  // Before: the store tree as is.
  {
    std::vector<std::uint64_t> b;
    int levels = 0;
    std::function<void(const TileKey&, int)> count = [&](const TileKey& k, int d) {
      b.push_back(bytesOf(k));
      levels = std::max(levels, d + 1);
      for (const auto& c : kidsOf(k)) count(c, d + 1);
    };
    for (const auto& r : roots) count(r, 0);
    plan.before = treeStats(b, levels);
  }

  std::vector<std::uint64_t> b;
  int levels = 0;
  for (const auto& o : plan.nodes) {
    b.push_back(o.content.empty() ? 0 : o.bytes);
    levels = std::max(levels, o.depth + 1);
  }
  plan.after = treeStats(b, levels);
  return plan;
}

namespace {
nlohmann::ordered_json statsJson(const TreeStats& s) {
  return {{"nodes", s.nodes}, {"contents", s.contents}, {"levels", s.levels}, {"bytes", s.bytes},
          {"mean_bytes", s.meanBytes}, {"median_bytes", s.medianBytes}};
}
}  // namespace

std::string planJson(const MergePlan& plan) {
  nlohmann::ordered_json j;
  j["format_version"] = 1;
  j["merges"] = plan.merges;
  j["before"] = statsJson(plan.before);
  j["after"] = statsJson(plan.after);
  auto arr = nlohmann::ordered_json::array();
  for (const auto& o : plan.nodes) {
    nlohmann::ordered_json n;
    n["key"] = o.info.key.name();
    n["parent"] = o.parent ? o.parent->name() : std::string();
    auto c = nlohmann::ordered_json::array();
    for (const auto& k : o.content) c.push_back(k.name());
    n["content"] = c;
    n["bytes"] = o.bytes;
    n["geometric_error"] = o.info.geometricError;
    arr.push_back(std::move(n));
  }
  j["nodes"] = arr;
  return j.dump();
}

std::string outputNodeHash(const OutputNode& node) {
  std::string s = node.info.key.name();
  for (const auto& k : node.content) s += "|" + k.name();
  return record::fnvHex(s);
}

Mesh concatenateMeshes(std::vector<Mesh> meshes) {
  if (meshes.empty()) return {};
  Mesh out = std::move(meshes.front());
  for (std::size_t i = 1; i < meshes.size(); ++i) out.append(std::move(meshes[i]));
  return out;
}

}  // namespace citylod

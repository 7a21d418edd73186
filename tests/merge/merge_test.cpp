// The depth-first merge pass (stages/merge): output tree from node records, no store.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "stages/merge/merge.h"

using namespace citylod;

namespace {

/// A node; its triangles are bytes / 10 unless given.
MergeInput node(std::uint8_t level, std::uint32_t x, std::uint32_t y, std::uint64_t bytes, double error,
                std::uint64_t triangles = 0) {
  MergeInput m;
  m.info.key = TileKey{level, x, y};
  m.info.geometricError = error;
  m.info.triangles = bytes ? (triangles ? triangles : std::max<std::uint64_t>(1, bytes / 10)) : 0;
  m.info.texels = bytes ? 64 : 0;
  const double s = 100.0 / double(1u << level);
  m.info.contentBounds.extend(std::array<double, 3>{x * s, y * s, 0}.data());
  m.info.contentBounds.extend(std::array<double, 3>{(x + 1) * s, (y + 1) * s, 10}.data());
  m.info.subtreeBounds = m.info.contentBounds;
  m.bytes = bytes;
  return m;
}

/// A full quadtree of depth `leafLevel`: leaves of `leafBytes`, each parent `ratio` of its children.
std::vector<MergeInput> pyramid(int leafLevel, std::uint64_t leafBytes, double ratio) {
  std::vector<MergeInput> v;
  std::uint64_t bytes = leafBytes;
  double error = 0;
  for (int l = leafLevel; l >= 0; --l) {
    const std::uint32_t n = 1u << l;
    for (std::uint32_t x = 0; x < n; ++x)
      for (std::uint32_t y = 0; y < n; ++y) v.push_back(node(std::uint8_t(l), x, y, bytes, error));
    bytes = std::uint64_t(double(bytes) * 4 * ratio);
    error = error * 2 + 1;
  }
  return v;
}

std::map<TileKey, const OutputNode*> index(const MergePlan& p) {
  std::map<TileKey, const OutputNode*> m;
  for (const auto& o : p.nodes) m[o.info.key] = &o;
  return m;
}

/// Every tree invariant the exporter relies on.
void expectWellFormed(const MergePlan& p, const std::vector<MergeInput>& in) {
  const auto byKey = index(p);
  std::map<TileKey, int> usedAsContent;
  std::uint64_t leafCount = 0, leafCovered = 0;
  std::map<TileKey, bool> isLeaf;
  for (const auto& n : in) isLeaf[n.info.key] = true;
  for (const auto& n : in)
    if (n.info.key.level > 0) isLeaf[n.info.key.parent()] = false;
  for (const auto& o : p.nodes) {
    if (o.parent) {
      ASSERT_TRUE(byKey.count(*o.parent)) << o.info.key.name();
      const OutputNode& par = *byKey.at(*o.parent);
      EXPECT_LE(o.info.geometricError, par.info.geometricError) << "error never increases towards the leaves";
      EXPECT_EQ(o.depth, par.depth + 1);
    }
    for (const auto& k : o.content) {
      ++usedAsContent[k];
      if (isLeaf[k]) ++leafCovered;
    }
  }
  for (const auto& [k, leaf] : isLeaf) leafCount += leaf;
  EXPECT_EQ(leafCovered, leafCount) << "every leaf is in the output exactly once";
  for (const auto& [k, n] : usedAsContent) EXPECT_EQ(n, 1) << k.name() << " used more than once";
}

}  // namespace

TEST(Merge, DisabledIsTheStoreTreeAsIs) {
  const auto in = pyramid(3, 1000, 0.25);
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.enabled = false;
  const MergePlan p = planMerge(in, o);
  EXPECT_EQ(p.nodes.size(), in.size());
  EXPECT_EQ(p.merges, 0u);
  EXPECT_EQ(p.before.levels, 4);
  EXPECT_EQ(p.after.levels, 4);
  EXPECT_EQ(p.before.bytes, p.after.bytes);
  for (const auto& n : p.nodes) {
    ASSERT_EQ(n.content.size(), 1u);
    EXPECT_EQ(n.content[0], n.info.key);
    EXPECT_FALSE(n.merged());
  }
  expectWellFormed(p, in);
}

TEST(Merge, WellSimplifiedLargeTreeIsKept) {
  const auto in = pyramid(3, 1 << 20, 0.25);
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.minBytes = 64 << 10;
  o.maxRatio = 0.5;
  const MergePlan p = planMerge(in, o);
  EXPECT_EQ(p.merges, 0u);
  EXPECT_EQ(p.after.levels, 4);
}

TEST(Merge, BarelySimplerParentsAreReplacedByTheirChildren) {
  // Every parent is 90% of its children: at the root the children replace it, then their
  // children replace them, ... down to the leaves: one tile with every leaf.
  const auto in = pyramid(2, 1000, 0.9);
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.6;
  const MergePlan p = planMerge(in, o);
  ASSERT_EQ(p.nodes.size(), 1u);
  EXPECT_EQ(p.nodes[0].content.size(), 16u);
  EXPECT_EQ(p.nodes[0].info.key, (TileKey{0, 0, 0}));
  EXPECT_EQ(p.nodes[0].info.geometricError, 0.0) << "carries the leaf level";
  EXPECT_EQ(p.after.levels, 1);
  EXPECT_EQ(p.after.bytes, 16000u);
  EXPECT_EQ(p.nodes[0].info.triangles, 1600u) << "16 leaves of 100";
  expectWellFormed(p, in);
}

TEST(Merge, SmallSiblingsAreMergedAndTheLevelSkipped) {
  // Leaves of 10 kB (40 kB per sibling set) under a threshold of 64 kB: each L2 parent gets its
  // four leaves; higher levels stay (their siblings are larger).
  const auto in = pyramid(3, 10000, 0.5);
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.minBytes = 64000;
  o.maxRatio = 0.9;
  const MergePlan p = planMerge(in, o);
  const auto byKey = index(p);
  EXPECT_EQ(p.merges, 16u);
  EXPECT_EQ(p.after.levels, 3);
  EXPECT_EQ(p.before.levels, 4);
  ASSERT_TRUE(byKey.count(TileKey{2, 1, 3}));
  const OutputNode& m = *byKey.at(TileKey{2, 1, 3});
  EXPECT_TRUE(m.merged());
  ASSERT_EQ(m.content.size(), 4u);
  EXPECT_EQ(m.content[0], (TileKey{3, 2, 6}));
  EXPECT_EQ(m.info.geometricError, 0.0);
  EXPECT_EQ(m.bytes, 40000u);
  EXPECT_FALSE(byKey.count(TileKey{3, 2, 6})) << "merged leaves are not tiles of their own";
  EXPECT_EQ(p.after.contents, 1u + 4u + 16u);
  EXPECT_DOUBLE_EQ(p.after.medianBytes, 40000.0);
  expectWellFormed(p, in);
}

TEST(Merge, MergedNodeTakesTheGrandchildrenAndTheirLevelError) {
  // Root 900 over four L1 of 250 (ratio 0.9: merged), each over four L2 leaves of 500 (L1 is 1/8 of
  // its children: kept below). The merged root has the L1 contents, error of L1, children L2.
  std::vector<MergeInput> in{node(0, 0, 0, 900, 8)};
  for (std::uint32_t x = 0; x < 2; ++x)
    for (std::uint32_t y = 0; y < 2; ++y) {
      in.push_back(node(1, x, y, 250, 3));
      for (int i = 0; i < 4; ++i) in.push_back(node(2, 2 * x + (i & 1), 2 * y + (i >> 1), 500, 0));
    }
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.6;
  const MergePlan p = planMerge(in, o);
  EXPECT_EQ(p.merges, 1u);
  ASSERT_EQ(p.nodes.size(), 17u);
  const OutputNode& r = p.nodes[0];
  EXPECT_EQ(r.info.key, (TileKey{0, 0, 0}));
  EXPECT_EQ(r.content.size(), 4u);
  EXPECT_EQ(r.info.geometricError, 3.0);
  for (std::size_t i = 1; i < p.nodes.size(); ++i) {
    ASSERT_TRUE(p.nodes[i].parent.has_value());
    EXPECT_EQ(*p.nodes[i].parent, r.info.key);
    EXPECT_EQ(p.nodes[i].info.key.level, 2);
  }
  expectWellFormed(p, in);
}

TEST(Merge, SingleChildChainCollapses) {
  // L0 -> L1 -> L2 -> L3, one child each, each parent 95% of its child (a stalled chain).
  std::vector<MergeInput> in{node(0, 0, 0, 857, 3), node(1, 0, 0, 902, 2), node(2, 0, 0, 950, 1), node(3, 0, 0, 1000, 0)};
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.6;
  const MergePlan p = planMerge(in, o);
  ASSERT_EQ(p.nodes.size(), 1u);
  EXPECT_EQ(p.nodes[0].content, std::vector<TileKey>{(TileKey{3, 0, 0})});
  EXPECT_EQ(p.merges, 3u);
  expectWellFormed(p, in);
}

TEST(Merge, TileSizeCapStopsMerges) {
  const auto in = pyramid(2, 1000, 0.9);
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.6;
  o.maxTileBytes = 5000;  // four leaves (4000) fit, sixteen do not
  const MergePlan p = planMerge(in, o);
  for (const auto& n : p.nodes)
    if (n.merged()) {
      EXPECT_LE(n.bytes, 5000u) << n.info.key.name();
    }
  EXPECT_GT(p.after.contents, 1u);
  expectWellFormed(p, in);
}

TEST(Merge, EmptyGroupingNodesAndFailedSubtrees) {
  // Parents without content (pipeline without lod): nothing to compare against, only the
  // volume rule merges; an empty sibling's children still come up.
  std::vector<MergeInput> in{node(0, 0, 0, 0, 4), node(1, 0, 0, 0, 2), node(1, 1, 0, 300, 2)};
  for (int i = 0; i < 4; ++i) in.push_back(node(2, std::uint32_t(i & 1), std::uint32_t(i >> 1), 100, 0));
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.5;
  MergePlan p = planMerge(in, o);
  EXPECT_EQ(p.merges, 0u);
  o.minBytes = 1000;
  p = planMerge(in, o);
  EXPECT_GE(p.merges, 1u);
  expectWellFormed(p, in);
  const auto byKey = index(p);
  ASSERT_TRUE(byKey.count(TileKey{0, 0, 0}));
  // Twice: the L1 siblings (300 bytes), then the L2 leaves of the empty one with the L1 leaf,
  // which has nothing below it, carried along.
  const auto& c = byKey.at(TileKey{0, 0, 0})->content;
  ASSERT_EQ(c.size(), 5u);
  EXPECT_EQ(c[4], (TileKey{1, 1, 0}));
  EXPECT_EQ(p.merges, 2u);
  EXPECT_EQ(p.nodes.size(), 1u);
}

TEST(Merge, PlanJsonAndHashesAreDeterministic) {
  const auto in = pyramid(3, 10000, 0.5);
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.minBytes = 64000;
  o.maxRatio = 0.9;
  const MergePlan a = planMerge(in, o);
  auto shuffled = in;
  std::reverse(shuffled.begin(), shuffled.end());
  const MergePlan b = planMerge(shuffled, o);
  EXPECT_EQ(planJson(a), planJson(b));
  const auto j = nlohmann::json::parse(planJson(a));
  EXPECT_EQ(j["nodes"].size(), a.nodes.size());
  EXPECT_EQ(j["after"]["levels"], 3);
  // A node's hash changes with its content list.
  const auto byKey = index(a);
  const OutputNode& m = *byKey.at(TileKey{2, 0, 0});
  OutputNode changed = m;
  changed.content.pop_back();
  EXPECT_NE(outputNodeHash(m), outputNodeHash(changed));
  EXPECT_EQ(outputNodeHash(m), outputNodeHash(*index(b).at(TileKey{2, 0, 0})));
}

TEST(Merge, ConcatenatedMeshKeepsTexturesAndRemapsFaceIds) {
  auto quad = [](double x0, int textures) {
    Mesh m;
    m.positions = {x0, 0, 0, x0 + 1, 0, 0, x0 + 1, 1, 0, x0, 1, 0};
    m.uvs = {0, 0, 1, 0, 1, 1, 0, 1};
    m.indices = {0, 1, 2, 0, 2, 3};
    for (int t = 0; t < textures; ++t) {
      Texture tex;
      tex.format = ImageFormat::Jpeg;
      tex.bytes = {std::uint8_t(0xFF), std::uint8_t(0xD8), std::uint8_t(t + 10 * textures)};
      m.textures.push_back(tex);
    }
    m.faceTexture = {0, std::uint32_t(textures - 1)};
    return m;
  };
  std::vector<Mesh> parts{quad(0, 1), quad(2, 2), quad(4, 1)};
  const Mesh m = concatenateMeshes(std::move(parts));
  EXPECT_EQ(m.validate(), "");
  EXPECT_EQ(m.vertexCount(), 12u);
  EXPECT_EQ(m.triangleCount(), 6u);
  ASSERT_EQ(m.textures.size(), 4u);
  EXPECT_EQ(m.faceTexture, (std::vector<std::uint32_t>{0, 0, 1, 2, 3, 3}));
  EXPECT_EQ(m.textures[2].bytes[2], 21) << "the second part's second texture";
  EXPECT_EQ(m.indices[6], 4u);
  EXPECT_DOUBLE_EQ(m.bounds().max[0], 5.0);
}

TEST(Merge, StatsMeanAndMedian) {
  const TreeStats s = treeStats({0, 10, 30, 20, 0, 40}, 3);
  EXPECT_EQ(s.nodes, 6u);
  EXPECT_EQ(s.contents, 4u);
  EXPECT_EQ(s.bytes, 100u);
  EXPECT_DOUBLE_EQ(s.meanBytes, 25.0);
  EXPECT_DOUBLE_EQ(s.medianBytes, 25.0);
  EXPECT_EQ(s.levels, 3);
  EXPECT_EQ(validateMergeOptions(MergeOptions{}), "");
  MergeOptions bad;
  bad.maxRatio = 0;
  EXPECT_NE(validateMergeOptions(bad), "");
}

TEST(Merge, RatioIsTrianglesNotBytes) {
  // texture: downscale on chart soup: the parent's atlas is a quarter of its children's, but its
  // geometry barely simplified (90% of their triangles): merged. The converse is kept.
  auto tree = [](std::uint64_t rootBytes, std::uint64_t rootTriangles) {
    std::vector<MergeInput> in{node(0, 0, 0, rootBytes, 2, rootTriangles)};
    for (int i = 0; i < 4; ++i) in.push_back(node(1, std::uint32_t(i & 1), std::uint32_t(i >> 1), 500, 0, 250));
    return in;
  };
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.66;
  EXPECT_EQ(planMerge(tree(500, 900), o).merges, 1u);
  EXPECT_EQ(planMerge(tree(1900, 100), o).merges, 0u);
}

namespace {
/// Store level of every content node of each output depth (whole levels: one level per depth).
std::map<int, std::set<int>> contentLevelsPerDepth(const MergePlan& p) {
  std::map<int, std::set<int>> m;
  for (const auto& o : p.nodes)
    for (const auto& k : o.content) m[o.depth].insert(k.level);
  return m;
}
}  // namespace

// lod.simplify_borders decimates every level's node sides apart from the other levels': a merged
// node next to an unmerged one would crack, so with whole levels a store level merges away
// everywhere or nowhere. One barely simpler L1 node among four: merged alone per node, kept with
// whole levels; all four barely simpler: the level goes everywhere; the root (one sibling set) is
// decided alike in both modes.
TEST(Merge, WholeLevelsMergeALevelEverywhereOrNowhere) {
  auto tree = [](int barelySimpler, std::uint64_t rootTriangles) {
    std::vector<MergeInput> in{node(0, 0, 0, 4000, 8, rootTriangles)};
    for (std::uint32_t i = 0; i < 4; ++i) {
      const std::uint32_t x = i & 1, y = i >> 1;
      in.push_back(node(1, x, y, 2000, 3, int(i) < barelySimpler ? 380 : 100));
      for (int j = 0; j < 4; ++j) in.push_back(node(2, 2 * x + (j & 1), 2 * y + (j >> 1), 1000, 0, 100));
    }
    return in;
  };
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.9;
  const auto one = tree(1, 100);
  const MergePlan perNode = planMerge(one, o);
  EXPECT_EQ(perNode.merges, 1u);
  EXPECT_EQ(contentLevelsPerDepth(perNode)[1], (std::set<int>{1, 2})) << "two store levels side by side";
  const MergePlan whole = planMerge(one, o, true);
  EXPECT_EQ(whole.merges, 0u);
  EXPECT_TRUE(whole.wholeLevels);
  EXPECT_FALSE(perNode.wholeLevels);
  EXPECT_EQ(planJson(whole), planJson(planMerge(one, [] {
                                        MergeOptions off;
                                        off.enabled = false;
                                        return off;
                                      }())));
  expectWellFormed(whole, one);

  const auto all = tree(4, 100);
  const MergePlan wholeAll = planMerge(all, o, true);
  EXPECT_EQ(wholeAll.merges, 4u);
  EXPECT_EQ(planJson(wholeAll), planJson(planMerge(all, o))) << "every set qualifies: the per-node plan";
  const auto levels = contentLevelsPerDepth(wholeAll);
  ASSERT_EQ(levels.size(), 2u);
  EXPECT_EQ(levels.at(0), (std::set<int>{0}));
  EXPECT_EQ(levels.at(1), (std::set<int>{2}));
  expectWellFormed(wholeAll, all);

  // The root barely simpler than its four children: merged in both modes; below it, the one
  // barely simpler L1 node merges only per node.
  const auto root = tree(1, 700);
  const MergePlan rootWhole = planMerge(root, o, true);
  EXPECT_EQ(rootWhole.merges, 1u);
  EXPECT_EQ(rootWhole.nodes.front().content.size(), 4u);
  const auto rootLevels = contentLevelsPerDepth(rootWhole);
  EXPECT_EQ(rootLevels.at(0), (std::set<int>{1}));
  EXPECT_EQ(rootLevels.at(1), (std::set<int>{2}));
  EXPECT_EQ(planMerge(root, o).merges, 1u) << "per node the L1 content set is then compared as one";
  expectWellFormed(rootWhole, root);
}

// A truncated pyramid (leaves at two levels): a leaf above the deepest level has no sibling set of
// its own and does not block its level; the byte cap on any set blocks the whole level.
TEST(Merge, WholeLevelsWithCarriedLeavesAndTheByteCap) {
  std::vector<MergeInput> in{node(0, 0, 0, 4000, 8, 100)};
  for (std::uint32_t i = 0; i < 4; ++i) {
    const std::uint32_t x = i & 1, y = i >> 1;
    in.push_back(node(1, x, y, 2000, i == 3 ? 0 : 3, 380));
    if (i == 3) continue;  // a leaf at level 1
    for (int j = 0; j < 4; ++j) in.push_back(node(2, 2 * x + (j & 1), 2 * y + (j >> 1), 1000, 0, 100));
  }
  MergeOptions o;
  o.minBytes = 0;
  o.maxTileBytes = 0;
  o.maxRatio = 0.9;
  const MergePlan p = planMerge(in, o, true);
  EXPECT_EQ(p.merges, 3u);
  expectWellFormed(p, in);
  o.maxTileBytes = 3999;  // each L1 set is 4000 bytes: none fits, so none merges
  const MergePlan capped = planMerge(in, o, true);
  EXPECT_EQ(capped.merges, 0u);
  o.maxTileBytes = 4000;
  EXPECT_EQ(planMerge(in, o, true).merges, 3u);
}

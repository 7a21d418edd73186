// The depth-first merge pass (issue 6, item 3): the thesis's node optimization on the LOD tree.
//
// The store's LOD pyramid stays as built (non-destructive); this pass computes the OUTPUT tree
// that export writes. Walking depth first from the root, at every output node it looks at the
// set of its children (siblings of each other): their total data volume (estimated encoded
// bytes) and the simplification ratio of the node's own content against them (triangles).
// Where the siblings' volume is below `minBytes`, or the node is barely simpler than its
// children (its triangles >= `maxRatio` times theirs), the siblings are merged: their contents, concatenated, become the node's content
// (the node keeps its key and place) and their children become its children, so one level of
// the tree is skipped there. The test repeats on the new children (a run of single-child levels
// collapses in one walk). A merge never makes a content larger than `maxTileBytes`.
//
// Geometric error of a merged node: that of the level it now carries (the max of the merged
// siblings'), which is never below its new children's, and never above its parent's.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/core/mesh.h"
#include "engine/core/node.h"

namespace citylod {

struct MergeOptions {
  bool enabled = true;                     ///< `merge.enabled`
  std::uint64_t minBytes = 64u << 10;      ///< `merge.min_bytes`: siblings smaller than this in total are merged
  double maxRatio = 0.9;                   ///< `merge.max_ratio`: merge when parent triangles >= this * children's
                                           ///< (0.9: above lod.target_ratio's default 0.8 for the levels near the leaves)
  std::uint64_t maxTileBytes = 4u << 20;   ///< `merge.max_tile_bytes`: never merge into a larger content (0 = no cap)
};

/// Empty when usable, else what is wrong.
std::string validateMergeOptions(const MergeOptions& options);

/// One store node as the pass sees it.
struct MergeInput {
  NodeInfo info;
  std::uint64_t bytes = 0;  ///< estimated content bytes (0 when the node has no content)
};

/// One tile of the output tree.
struct OutputNode {
  NodeInfo info;                    ///< key (the place in the tree), error, bounds, triangles, texels
  std::optional<TileKey> parent;    ///< output parent (none for a top node)
  std::vector<TileKey> content;     ///< store nodes whose meshes form the content, in depth-first order
  std::uint64_t bytes = 0;          ///< estimated content bytes
  int depth = 0;                    ///< depth in the output tree (top nodes 0)
  bool merged() const { return content.size() != 1 || content.front() != info.key; }
};

struct TreeStats {
  std::size_t nodes = 0;      ///< tiles of the tree
  std::size_t contents = 0;   ///< tiles with content
  int levels = 0;             ///< depth of the deepest tile + 1
  std::uint64_t bytes = 0;    ///< total content bytes
  double meanBytes = 0;       ///< per tile with content
  double medianBytes = 0;     ///< per tile with content
};

struct MergePlan {
  std::vector<OutputNode> nodes;  ///< depth-first pre-order of the output tree
  std::size_t merges = 0;         ///< sibling sets merged
  bool wholeLevels = false;       ///< merged per store level (planMerge's wholeLevels, the pass on)
  TreeStats before, after;        ///< the store tree as is, and the output tree (estimated bytes)
};

/// Stats of a list of per-tile byte sizes (zeros are tiles without content).
TreeStats treeStats(const std::vector<std::uint64_t>& bytesPerTile, int levels);

/// The output tree of `nodes` (any order; a node's parent is key.parent() when present).
/// Deterministic. With options.enabled false it is the store tree as is. With `wholeLevels` a store
/// level is merged away everywhere or nowhere (every sibling set of that level qualifies, given the
/// levels above): each output depth then shows one store level, as `lod.simplify_borders` needs
/// (its node sides are decimated per level, so nodes of two levels side by side would crack).
MergePlan planMerge(const std::vector<MergeInput>& nodes, const MergeOptions& options, bool wholeLevels = false);

/// Estimated encoded content bytes of a node: encoded texture bytes plus a Draco-size
/// estimate of the geometry (triangles * `bytesPerTriangle`).
std::uint64_t estimateContentBytes(std::uint64_t textureBytes, std::uint64_t triangles, double bytesPerTriangle = 7.0);

/// A plan as JSON text (stored as a meta record; also its hash per node for export).
std::string planJson(const MergePlan& plan);
/// Hash of what one output node's content depends on (its content keys), hex.
std::string outputNodeHash(const OutputNode& node);

/// The meshes of the content nodes concatenated into one (textures kept, face texture ids
/// remapped). `meshes` in the order of OutputNode::content.
Mesh concatenateMeshes(std::vector<Mesh> meshes);

}  // namespace citylod

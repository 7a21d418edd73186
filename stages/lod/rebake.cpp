// A leaf re-atlased from its own textures (export.rebake_leaves; issue 20 item 2). ContextCapture's
// leaf atlases are chart soup on mostly empty pages (a quarter of the page texels under a chart on
// production5): the leaf's charts are grown on the leaf itself (the lod's chart options), packed,
// and baked from the leaf at its own texel density with the bake's area filter, so the texels per
// metre stay and the padding goes. The page texels never exceed the leaf's own.
#include "stages/lod/lod.h"

#include "stages/retexture/retexture.h"

namespace citylod {

Mesh rebakeLeaf(const Mesh& leaf, const LodOptions& options, Diagnostics& diagnostics, LodResult::Atlas* atlas) {
  std::uint64_t texels = 0;
  for (const auto& t : leaf.textures) texels += std::uint64_t(t.width) * t.height;
  if (leaf.triangleCount() == 0 || leaf.textures.empty() || !leaf.hasUvs() || texels == 0) return leaf;
  RetextureOptions ro;
  ro.maxAtlasSize = options.maxAtlasSize;
  ro.jpegQuality = options.jpegQuality;
  ro.densityRatio = 1.0;   // the leaf's own texel density
  ro.maxTexels = texels;   // never more page texels than the leaf had
  ro.packer = options.packer;
  ro.reuseSourceUv = false;
  ro.charts = options.charts;
  ro.segment.hingeMerges = options.chartHinges;
  ro.bakeFootprintTaps = options.bakeTaps;
  ro.pack = options.pack;
  RetextureResult rr = retexture(leaf, leaf, ro);
  if (rr.diagnostics.hasErrors() || rr.mesh.triangleCount() == 0) {
    // The leaf as it is: a re-atlas that fails costs bytes, not the tile.
    for (const auto& d : rr.diagnostics.items)
      if (d.severity == Severity::Error) diagnostics.warning(d.file, "rebake_leaves: leaf kept as it is: " + d.message);
    return leaf;
  }
  if (atlas)
    *atlas = {rr.stats.charts, rr.stats.pages, rr.stats.texels, rr.stats.packNet, rr.stats.packNetBound, rr.stats.utilization};
  return std::move(rr.mesh);
}

}  // namespace citylod

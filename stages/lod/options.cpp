#include "stages/lod/options.h"

namespace citylod {

namespace {

using L = LodOptions;

/// `target_ratio`: one number for every level, or a list from the finest level up. Canonical
/// form: the trailing entries equal to the last one are folded into `targetRatio`.
void setTargetRatio(L& o, const OptionValue& v) {
  std::vector<double> ratios;
  for (const auto& item : v.items) ratios.push_back(options_detail::parse<double>(item));
  if (ratios.empty()) throw OptionValueError("must list at least one ratio (got [])");
  for (double r : ratios)
    if (!(r > 0 && r <= 1))
      throw OptionValueError(std::string(v.list ? "every ratio must be in (0, 1]" : "must be in (0, 1]") + " (got " +
                             options_detail::numberText(r) + ")");
  o.targetRatio = ratios.back();
  ratios.pop_back();
  while (!ratios.empty() && ratios.back() == o.targetRatio) ratios.pop_back();
  o.targetRatioByHeight = ratios;
}

OptionValue getTargetRatio(const L& o) {
  if (o.targetRatioByHeight.empty()) return OptionValue::scalar(options_detail::numberText(o.targetRatio));
  OptionValue v;
  v.list = true;
  for (double r : o.targetRatioByHeight) v.items.push_back(options_detail::numberText(r));
  v.items.push_back(options_detail::numberText(o.targetRatio));
  return v;
}

OptionTable<L> makeTable() {
  OptionTable<L> t(Phase::Lod);
  t.choice("texture", [](L& o) -> std::string& { return o.texture; }, {"downscale", "rebuild"}, "downscale",
           "`rebuild`: simplify ignoring UV seams, rebuild each parent's atlas from its children (charts from the finer "
           "mesh's charts, LSCM, packing, baking); `downscale`: keep chart UVs, halve the children's atlases (the "
           "classic baseline, stalls on chart soup)");
  t.custom("target_ratio", "a number or a list of numbers", "each in (0, 1]", "", "0.3",
           "parent triangles / children's triangles: one number for every level, or a list from the finest level up "
           "(the default: the parents of the leaves and their parents keep 80%, every level above 25%; their geometric "
           "errors stay small, so a viewer stops there instead of fetching leaves: "
           "`bench/quality/RESULTS-viewer.md`)",
           setTargetRatio, getTargetRatio);
  t.range<std::uint32_t>("keep_pieces_below", [](L& o) -> std::uint32_t& { return o.keepPiecesBelow; }, 0, 1u << 30,
                         "faces", "0",
                         "connected pieces of fewer faces (lamp posts, cables, floating fragments of the "
                         "reconstruction) are kept whole instead of simplified away: erased, each sets its parent's "
                         "geometric error by its own size (production5: root 37.8 → 17.8 m, L1 19.1 → 12.7 m for "
                         "+4.5k root triangles); 0 = off");
  t.range<std::uint32_t>("max_atlas_size", [](L& o) -> std::uint32_t& { return o.maxAtlasSize; }, 64, 16384, "pixels",
                         "2048", "pixels per side of a parent atlas page");
  t.scalar<double>("border_tolerance", [](L& o) -> double& { return o.borderTolerance; },
                   [](const double& v) { return v >= 0; }, "must be >= 0", "metres", "0.5",
                   "open-border vertices this close to a node's footprint side (or outside it) are locked");
  t.flag("simplify_borders", [](L& o) -> bool& { return o.simplifyBorders; },
         "`texture: rebuild`: the open borders on a node's footprint sides are simplified too, the same way on "
         "both nodes of a side (per cell of the side's plane, as large as the level's error bound, the vertex nearest "
         "its centre kept; the rest collapsed along the border), so coarse levels do not keep their leaves' border "
         "resolution. Mars at `max_error_fraction: 0.05`: every level at 0.24-0.25 of the one below instead of "
         "0.29-0.48, crack-free; off by default: on production5 re-tiled as b3dm, isolated one- or two-triangle "
         "pieces on cell sides leave 13 vertices a level without a twin (`stages/lod/README.md`). With it "
         "the merge pass merges whole levels only (a level away everywhere or nowhere): nodes of two levels side "
         "by side, their sides decimated apart, would crack");
  t.scalar<double>("max_error_fraction", [](L& o) -> double& { return o.maxErrorFraction; },
                   [](const double& v) { return v > 0 && v <= 1; }, "must be in (0, 1]", "", "0.01",
                   "largest simplification error per level, as a fraction of the node's side");
  t.range<int>("jpeg_quality", [](L& o) -> int& { return o.jpegQuality; }, 1, 100, "", "70",
               "JPEG quality of rebuilt atlases (and of `downscale`'s pages); a viewer sees them minified through mip "
               "levels, where 80 measured better per byte than 90 (`bench/quality/RESULTS-viewer.md`)");
  t.choice("packer", [](L& o) -> std::string& { return o.packer; }, {"atlas", "shelf"}, "shelf",
           "chart placement of rebuilt atlases: `atlas` = `stages/pack` (hybrid rectangle/polygon packer, rotated "
           "templates; on the GPU when built with CUDA and a device is present, the same placements either way; the "
           "run report's `pack` says which path ran); `shelf` = chart boxes on shelves (faster, about a quarter less "
           "dense)");
  t.flag("reuse_source_uv", [](L& o) -> bool& { return o.reuseSourceUv; },
         "rebuilt atlases: a chart whose faces all come from one source chart keeps that chart's UVs (closest points "
         "on it, scaled to the level's density) when the map passes the LSCM checks (no flip, stretch ≤ 2, no "
         "overlap), else LSCM. Off: on production5 it measured equal to LSCM within 0.06 dB rendered "
         "(ContextCapture's single-source charts average ~2 faces, where LSCM is already exact); "
         "`stages/retexture/README.md` \"Source-UV reuse\"");
  t.choice("charts", [](L& o) -> std::string& { return o.charts; }, {"source", "grow"}, "source",
           "rebuilt atlases: `grow` = charts grown on the simplified mesh (smoothed-normal cones, a curvature budget, "
           "discs only, split only where LSCM fails, small charts merged where the union still maps cleanly: "
           "`stages/retexture/segment.h`); on production5 2–3x the faces per chart of `source` and 20–24% fewer "
           "bytes per view at higher PSNR at every distance in the viewer benchmark "
           "(`bench/quality/RESULTS-viewer.md`); `source` = charts from the finer mesh's charts (each face votes for "
           "the one it covers; ContextCapture's chart soup leaves 4–6 faces a chart)");
  t.flag("chart_hinges", [](L& o) -> bool& { return o.chartHinges; },
         "rebuilt atlases, `charts: grow`: a verified merge whose union is no disc or whose map fails may join the "
         "two charts across one edge instead (the smaller one's map laid onto the other's along it, a seam inside "
         "the chart): double layers and folded fins stop being charts of their own. On production5 1.6 / 1.5 / 1.4x "
         "the faces per chart at levels 0 / 1 / 2 but 5% more atlas texels (the packer fits the flapped shapes less "
         "tightly) at the same PSNR in the viewer benchmark: off (`bench/retexture/RESULTS.md`)");
  t.range<int>("bake_taps", [](L& o) -> int& { return o.bakeTaps; }, 1, 8, "", "1",
               "rebuilt atlases: a texel takes the mean of up to N x N bilinear lookups spread over its footprint in "
               "the finer texture (2 x 2 at the usual half density); 1 = one lookup at its centre, which aliases. On "
               "production5 (quality config) +0.5 / +0.5 / +0.6 dB at levels 0 / 1 / 2 and 5–8% fewer texture bytes "
               "against 1");
  t.scalar<double>("texel_density_ratio", [](L& o) -> double& { return o.texelDensityRatio; },
                   [](const double& v) { return v >= 0.25 && v <= 1; }, "must be in [0.25, 1]", "", "0.6",
                   "rebuilt atlases: a parent's texels per metre over its children's (0.5: a level seen from twice as "
                   "far gets half the density); the atlas is capped at 2 ratio² of the children's texels. "
                   "`configs/production5-quality.yaml` uses 0.6");
  t.choice("pack_queue", [](L& o) -> std::string& { return o.packQueue; }, {"auto", "on", "off"}, "off",
           "the pack queue stage (`engine/pack_queue.h`): the rebuilt atlases of the lod jobs running at once are "
           "packed in one `packChartSets` call (one GPU launch); `auto` = when the GPU path is available, `on`, "
           "`off`; never changes a placement (the report's `pack.queue` counts batches)")
      .enters(Phase::Run);
  return t;
}

}  // namespace

const OptionTable<LodOptions>& lodOptionTable() {
  static const OptionTable<LodOptions> table = makeTable();
  return table;
}

}  // namespace citylod

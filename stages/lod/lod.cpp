// LOD pyramid, first version ("downscale" texture mode): the classic approach that the
// texture-reconstruction stage must beat.
//
//   1. Merge the children's meshes (their textures come along) and weld bit-identical wedges.
//   2. Halve every child texture (area filter) and pack the halves into atlas pages with a
//      shelf packer; each half is framed by a replicated 2-texel gutter so bilinear filtering
//      and mipmaps never read a neighbour. UVs are remapped into the page.
//   3. Lock the open-border vertices on the parent's footprint sides (shared with same-level
//      neighbours: no cracks), then quadric-simplify with UV seams kept (stages/simplify).
//   (texture: rebuild) 2'-3'. Simplify ignoring UV seams (footprint border still locked, or with
//      lod.simplify_borders decimated the same way on both sides of it) and rebuild the atlas
//      from the merged children (stages/retexture).
//   4. geometricError = max(children's errors) + kErrorSafety x the sampled two-sided Hausdorff
//      distance between the parent and its merged children (stages/lod/hausdorff.h), and at
//      least the metres one texel of the new atlas covers, so viewers refine before the texture
//      blurs. Leaves keep 0. The children's errors bound their distance to the finest input
//      under them (same rule, by induction), so by the triangle inequality the parent's error
//      bounds its distance to the finest input under its footprint, both ways, without reading
//      the leaves; and it is never below a child's (monotone).
#include "stages/lod/lod.h"

#include "stages/lod/hausdorff.h"
#include "stages/retexture/retexture.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numeric>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace citylod {

namespace {

constexpr int kGutter = 2;

/// Sampling misses the exact maximum between samples: the measured distance is scaled by this.
/// (On production5, an independent sampler with 10x the samples, tools/cracks, finds at most
/// 1.0002x buildParent's maximum at the first rebuilt level, where the chain adds no slack;
/// tests/cracks checks every node of a production5 build against the leaves with it.)
constexpr double kErrorSafety = 1.1;
/// Area samples per direction: one per finer triangle, within these bounds (plus every vertex).
constexpr std::size_t kMinErrorSamples = 20000, kMaxErrorSamples = 1000000;

struct Placement {
  int page = 0, x = 0, y = 0;  ///< inner rectangle origin (after the gutter)
  int w = 0, h = 0;
};

/// Shelf packing of rectangles (w, h include the gutter) into pages of side `maxSize`,
/// tallest first. Deterministic. Page sizes are trimmed to the used area (multiples of 4).
std::vector<Placement> shelfPack(const std::vector<std::pair<int, int>>& sizes, int maxSize,
                                 std::vector<std::pair<int, int>>& pageSizes) {
  std::vector<std::size_t> order(sizes.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return sizes[a].second != sizes[b].second ? sizes[a].second > sizes[b].second : sizes[a].first > sizes[b].first;
  });
  std::vector<Placement> out(sizes.size());
  int page = -1, shelfY = 0, shelfH = 0, cursorX = 0;
  auto newPage = [&] {
    ++page;
    pageSizes.push_back({0, 0});
    shelfY = 0;
    shelfH = 0;
    cursorX = 0;
  };
  newPage();
  for (std::size_t i : order) {
    const int w = std::min(sizes[i].first, maxSize), h = std::min(sizes[i].second, maxSize);
    if (cursorX + w > maxSize) {  // next shelf
      shelfY += shelfH;
      shelfH = 0;
      cursorX = 0;
    }
    if (shelfY + h > maxSize) newPage();
    out[i] = {page, cursorX + kGutter, shelfY + kGutter, w - 2 * kGutter, h - 2 * kGutter};
    cursorX += w;
    shelfH = std::max(shelfH, h);
    auto& ps = pageSizes[std::size_t(page)];
    ps.first = std::max(ps.first, cursorX);
    ps.second = std::max(ps.second, shelfY + shelfH);
  }
  for (auto& ps : pageSizes) {
    ps.first = (ps.first + 3) / 4 * 4;
    ps.second = (ps.second + 3) / 4 * 4;
  }
  return out;
}

double triangleArea3(const double* a, const double* b, const double* c) {
  const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
  const double v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  const double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
  return 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
}

/// texture: rebuild, step 2': simplify ignoring UV seams, the footprint sides locked (or, with
/// lod.simplify_borders, decimated as the node across decimates them), small pieces locked.
void simplifyAcrossSeams(Mesh& m, const std::array<double, 4>& fp, const LodOptions& options, std::uint8_t freeSides,
                         SimplifyOptions& so, LodResult& r) {
  so.ignoreSeams = true;
  if (options.simplifyBorders) {
    FootprintBorderPlan plan = planFootprintBorder(m, fp[0], fp[1], fp[2], fp[3], options.borderTolerance, so.maxError, freeSides);
    so.locked = std::move(plan.locked);
    lockSmallComponents(m, options.keepPiecesBelow, so.locked);
    // What the side's plan removes goes whatever else holds it: the neighbour removes it too.
    for (std::size_t v = 0; v < plan.remove.size(); ++v)
      if (plan.remove[v]) so.locked[v] = 0;
    so.mustRemove = std::move(plan.remove);
    r.borderPositions = plan.sidePositions;
  } else {
    so.locked = lockFootprintBorder(m, fp[0], fp[1], fp[2], fp[3], options.borderTolerance, freeSides);
    lockSmallComponents(m, options.keepPiecesBelow, so.locked);
  }
  r.simplify = simplifyMesh(m, so);
  r.borderRemoved = r.simplify.mustRemove - r.simplify.mustRemoveLeft;
  r.borderLeft = r.simplify.mustRemoveLeft;
  r.borderUnchecked = r.simplify.mustRemoveUnchecked;
}

}  // namespace

std::size_t estimateParentBytes(const std::vector<NodeInfo>& children) {
  std::size_t n = 16u << 20;
  for (const auto& c : children) n += std::size_t(c.texels) * 4 * 2 + std::size_t(c.triangles) * 400;
  return n;
}

LodResult buildParent(const TileKey& key, std::vector<std::pair<NodeInfo, Mesh>> children, const QuadtreeFrame& frame,
                      const LodOptions& options, std::uint8_t freeSides) {
  LodResult r;
  r.info.key = key;
  double childError = 0;
  Mesh& m = r.mesh;
  for (auto& [info, mesh] : children) {
    r.info.childMask |= std::uint8_t(1u << info.key.childIndex());
    r.info.subtreeBounds.extend(info.subtreeBounds);
    r.info.sourceTriangles += info.sourceTriangles;
    childError = std::max(childError, info.geometricError);
    if (!mesh.hasUvs() && mesh.vertexCount() > 0) mesh.uvs.assign(mesh.vertexCount() * 2, 0.f);
    m.append(std::move(mesh));
  }
  r.info.source = key.name();
  if (m.triangleCount() == 0) {
    r.info.geometricError = childError;
    return r;
  }

  const auto fp = frame.footprint(key);
  Mesh finer;  // the children merged: the parent's error is measured against it
  SimplifyOptions so;
  so.targetRatio = options.ratioAt(frame.leafLevel - int(key.level));
  so.maxError = options.maxErrorFraction * frame.nodeSize(key.level);
  if (options.texture == "rebuild") {
    // Simplify freely (UV seams ignored), then rebuild the texture from the merged children.
    std::uint64_t childTexels = 0;
    for (const auto& t : m.textures) childTexels += std::uint64_t(t.width) * t.height;
    finer = m;
    simplifyAcrossSeams(m, fp, options, freeSides, so, r);
    RetextureOptions ro;
    ro.maxAtlasSize = options.maxAtlasSize;
    ro.jpegQuality = options.jpegQuality;
    // The children's texels times 2 ratio^2 (half of them at the default ratio 0.5): room for
    // the gutters of the smaller charts, a bound where they would grow the atlas past it.
    const double ratio = options.texelDensityRatio;
    ro.maxTexels = std::max<std::uint64_t>(std::uint64_t(double(childTexels) * 2 * ratio * ratio), 64 * 64);
    ro.densityRatio = ratio;
    ro.packer = options.packer;
    ro.reuseSourceUv = options.reuseSourceUv;
    ro.charts = options.charts;
    ro.segment.hingeMerges = options.chartHinges;
    ro.bakeFootprintTaps = options.bakeTaps;
    ro.pack = options.pack;
    RetextureResult rr = retexture(m, finer, ro);
    r.packPath = rr.stats.packPath;
    r.atlas = {rr.stats.charts, rr.stats.pages, rr.stats.texels, rr.stats.packNet, rr.stats.packNetBound, rr.stats.utilization};
    r.diagnostics.merge(rr.diagnostics);
    if (rr.diagnostics.hasErrors() || rr.mesh.triangleCount() == 0) {
      if (!r.diagnostics.hasErrors()) r.diagnostics.error(r.info.source, "texture reconstruction produced no mesh");
      return r;
    }
    m = std::move(rr.mesh);
  } else {
  // --- 2. downscaled atlas -------------------------------------------------------------
    std::vector<cv::Mat> halves(m.textures.size());
    std::vector<std::pair<int, int>> sizes(m.textures.size());
    for (std::size_t t = 0; t < m.textures.size(); ++t) {
      const auto& tex = m.textures[t];
      cv::Mat img;
      try {
        img = cv::imdecode(cv::Mat(1, int(tex.bytes.size()), CV_8U, const_cast<std::uint8_t*>(tex.bytes.data())),
                           cv::IMREAD_COLOR);
      } catch (const cv::Exception& e) {
        r.diagnostics.error(r.info.source, "texture " + std::to_string(t) + " cannot be decoded: " + e.what());
        return r;
      }
      if (img.empty()) {
        r.diagnostics.error(r.info.source, "texture " + std::to_string(t) + " of a child cannot be decoded");
        return r;
      }
      cv::Mat half;
      const int w = std::max(4, img.cols / 2), h = std::max(4, img.rows / 2);
      cv::resize(img, half, cv::Size(w, h), 0, 0, cv::INTER_AREA);
      cv::copyMakeBorder(half, halves[t], kGutter, kGutter, kGutter, kGutter, cv::BORDER_REPLICATE);
      sizes[t] = {halves[t].cols, halves[t].rows};
    }
    std::vector<std::pair<int, int>> pageSizes;
    const auto place = shelfPack(sizes, int(options.maxAtlasSize), pageSizes);
    std::vector<cv::Mat> pages;
    for (const auto& ps : pageSizes) pages.emplace_back(ps.second, ps.first, CV_8UC3, cv::Scalar(0, 0, 0));
    for (std::size_t t = 0; t < halves.size(); ++t) {
      const auto& p = place[t];
      cv::Mat src = halves[t];
      const int w = std::min(src.cols, p.w + 2 * kGutter), h = std::min(src.rows, p.h + 2 * kGutter);
      src(cv::Rect(0, 0, w, h)).copyTo(pages[std::size_t(p.page)](cv::Rect(p.x - kGutter, p.y - kGutter, w, h)));
    }
    // Remap UVs: a vertex may be shared by faces of one texture only (wedges), so map per face
    // corner and split vertices if two textures ever share one.
    {
      std::vector<std::uint32_t> vtex(m.vertexCount(), kNoTexture);
      std::vector<float> newUv = m.uvs;
      for (std::size_t f = 0; f < m.triangleCount(); ++f) {
        const std::uint32_t t = m.faceTexture.empty() ? kNoTexture : m.faceTexture[f];
        for (int c = 0; c < 3; ++c) {
          std::uint32_t& vi = m.indices[3 * f + c];
          if (vtex[vi] == kNoTexture) {
            vtex[vi] = t;
          } else if (vtex[vi] != t) {  // split the wedge
            for (int d = 0; d < 3; ++d) m.positions.push_back(m.positions[3 * vi + d]);
            m.uvs.push_back(m.uvs[2 * vi]);
            m.uvs.push_back(m.uvs[2 * vi + 1]);
            newUv.push_back(m.uvs[2 * vi]);
            newUv.push_back(m.uvs[2 * vi + 1]);
            vtex.push_back(t);
            vi = std::uint32_t(m.vertexCount() - 1);
          }
        }
      }
      for (std::size_t v = 0; v < m.vertexCount(); ++v) {
        const std::uint32_t t = vtex[v];
        if (t == kNoTexture || t >= place.size()) continue;
        const auto& p = place[t];
        const auto& ps = pageSizes[std::size_t(p.page)];
        const float u = std::clamp(m.uvs[2 * v], 0.f, 1.f), w = std::clamp(m.uvs[2 * v + 1], 0.f, 1.f);
        newUv[2 * v] = float((p.x + double(u) * p.w) / ps.first);
        newUv[2 * v + 1] = float((p.y + double(w) * p.h) / ps.second);
      }
      m.uvs = std::move(newUv);
      for (auto& t : m.faceTexture)
        if (t != kNoTexture && t < place.size()) t = std::uint32_t(place[t].page);
    }
    m.textures.clear();
    for (const auto& pg : pages) {
      std::vector<unsigned char> buf;
      cv::imencode(".jpg", pg, buf, {cv::IMWRITE_JPEG_QUALITY, options.jpegQuality});
      Texture tex;
      tex.format = ImageFormat::Jpeg;
      tex.width = std::uint32_t(pg.cols);
      tex.height = std::uint32_t(pg.rows);
      tex.channels = 3;
      tex.bytes.assign(buf.begin(), buf.end());
      m.textures.push_back(std::move(tex));
    }
    m.texturesFilled = false;  // the halved atlases' gutters: a border replicated, not a fill

    // --- 3. simplify with the footprint border locked --------------------------------------
    weldExact(m);
    finer.positions = m.positions;
    finer.indices = m.indices;
    so.locked = lockFootprintBorder(m, fp[0], fp[1], fp[2], fp[3], options.borderTolerance, freeSides);
    lockSmallComponents(m, options.keepPiecesBelow, so.locked);
    r.simplify = simplifyMesh(m, so);

  }

  // --- 4. node info ----------------------------------------------------------------------
  double area3 = 0, areaTexels = 0;
  for (std::size_t f = 0; f < m.triangleCount(); ++f) {
    const auto* I = &m.indices[3 * f];
    area3 += triangleArea3(&m.positions[3 * I[0]], &m.positions[3 * I[1]], &m.positions[3 * I[2]]);
    const std::uint32_t t = m.faceTexture.empty() ? kNoTexture : m.faceTexture[f];
    if (t == kNoTexture) continue;
    const double W = m.textures[t].width, H = m.textures[t].height;
    const float* a = &m.uvs[2 * I[0]];
    const float* b = &m.uvs[2 * I[1]];
    const float* c = &m.uvs[2 * I[2]];
    areaTexels += 0.5 * std::abs(double(b[0] - a[0]) * (c[1] - a[1]) - double(c[0] - a[0]) * (b[1] - a[1])) * W * H;
  }
  const double texel = areaTexels > 0 ? std::sqrt(area3 / areaTexels) : 0;
  {
    const std::size_t samples = std::clamp<std::size_t>(finer.triangleCount(), kMinErrorSamples, kMaxErrorSamples);
    const std::uint64_t seed = (std::uint64_t(key.level) << 58) ^ (std::uint64_t(key.x) << 29) ^ std::uint64_t(key.y);
    const auto t0 = std::chrono::steady_clock::now();
    r.hausdorff = sampledHausdorff(m, finer, samples, seed, /*maxOnly=*/true);  // only the max is used
    r.hausdorffSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  double measured = r.hausdorff.value();
  if (!std::isfinite(measured)) {  // one side empty: the whole node is the error
    const Box3 b = finer.bounds();
    measured = frame.nodeSize(key.level);
    if (!b.empty())
      measured = std::hypot(b.max[0] - b.min[0], b.max[1] - b.min[1], b.max[2] - b.min[2]);
  }
  r.info.geometricError = std::max(childError + kErrorSafety * measured, texel);
  r.info.contentBounds = m.bounds();
  r.info.subtreeBounds.extend(r.info.contentBounds);
  r.info.triangles = m.triangleCount();
  r.info.textureCount = std::uint32_t(m.textures.size());
  for (const auto& t : m.textures) r.info.texels += std::uint64_t(t.width) * t.height;
  if (r.simplify.stalled)
    r.diagnostics.info(r.info.source, "simplification stalled at " +
                                          std::to_string(double(r.simplify.outputTriangles) /
                                                         double(std::max<std::uint64_t>(1, r.simplify.inputTriangles))) +
                                          " of the input triangles (UV seams and locked borders)");
  return r;
}

}  // namespace citylod

// The parent builder (texture: downscale) on hand-built children.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "stages/lod/lod.h"

using namespace citylod;

namespace {

// A child: an n x n grid over [x0, x0+size] x [y0, y0+size] (z = gentle bumps), one texture
// of a solid colour, UVs spanning the texture.
std::pair<NodeInfo, Mesh> child(const TileKey& key, const QuadtreeFrame& f, int n, cv::Scalar colour, double err) {
  const auto fp = f.footprint(key);
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = fp[0] + (fp[2] - fp[0]) * i / n, y = fp[1] + (fp[3] - fp[1]) * j / n;
      m.positions.insert(m.positions.end(), {x, y, 0.01 * std::sin(x) * std::cos(y)});
      m.uvs.push_back(float(i) / float(n));
      m.uvs.push_back(1.f - float(j) / float(n));
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const std::uint32_t a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {0, 0});
    }
  cv::Mat img(64, 64, CV_8UC3, colour);
  std::vector<unsigned char> buf;
  cv::imencode(".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, 95});
  Texture t;
  t.format = ImageFormat::Jpeg;
  t.width = t.height = 64;
  t.channels = 3;
  t.bytes.assign(buf.begin(), buf.end());
  m.textures.push_back(t);
  NodeInfo info;
  info.key = key;
  info.geometricError = err;
  info.contentBounds = m.bounds();
  info.subtreeBounds = info.contentBounds;
  info.triangles = m.triangleCount();
  info.sourceTriangles = info.triangles;
  info.texels = 64 * 64;
  return {info, m};
}

QuadtreeFrame frame() {
  QuadtreeFrame f;
  f.originX = 0;
  f.originY = 0;
  f.rootSize = 400;
  f.leafLevel = 2;
  return f;
}

}  // namespace

TEST(Lod, ParentSimplifiesKeepsFootprintBorderAndRaisesError) {
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  kids.push_back(child(parent.child(0), f, 16, {0, 0, 255}, 0.0));   // red (BGR)
  kids.push_back(child(parent.child(1), f, 16, {0, 255, 0}, 0.2));   // green
  const std::size_t inTris = kids[0].second.triangleCount() + kids[1].second.triangleCount();
  LodOptions o;
  o.texture = "downscale";
  o.targetRatioByHeight.clear();  // 25% at every level
  LodResult r = buildParent(parent, kids, f, o);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.validate(), "");
  EXPECT_LT(r.mesh.triangleCount(), inTris / 2) << "a flat grid simplifies well";
  EXPECT_GE(r.info.geometricError, 0.2) << "never below a child's error";
  EXPECT_EQ(r.info.childMask, 0b11);
  EXPECT_EQ(r.info.triangles, r.mesh.triangleCount());
  // Every output UV inside the page.
  for (float u : r.mesh.uvs) {
    EXPECT_GE(u, 0.f);
    EXPECT_LE(u, 1.f);
  }
  // The parent's footprint sides keep every input border vertex: the corners of each child
  // grid on the parent's outline (x = 0 / 200, y = 0 / 200) are still there, exactly.
  auto has = [&](double x, double y) {
    for (std::size_t v = 0; v < r.mesh.vertexCount(); ++v)
      if (r.mesh.positions[3 * v] == x && r.mesh.positions[3 * v + 1] == y) return true;
    return false;
  };
  for (int i = 0; i <= 16; ++i) {
    const double t = 100.0 * i / 16;
    EXPECT_TRUE(has(t, 0.0)) << "south side vertex x=" << t;
    EXPECT_TRUE(has(0.0, t)) << "west side vertex y=" << t;
    EXPECT_TRUE(has(100.0 + t, 0.0)) << "south side of child 1, x=" << 100 + t;
  }
}

namespace {
LodOptions mode(const char* texture) {
  LodOptions o;
  o.texture = texture;
  o.targetRatioByHeight.clear();  // 25% at every level: what these tests measure against
  return o;
}
}  // namespace

class LodModes : public ::testing::TestWithParam<const char*> {};

TEST_P(LodModes, AtlasKeepsEachChildsColourUnderItsFaces) {
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  kids.push_back(child(parent.child(0), f, 8, {0, 0, 255}, 0.0));
  kids.push_back(child(parent.child(3), f, 8, {255, 0, 0}, 0.0));
  LodResult r = buildParent(parent, kids, f, mode(GetParam()));
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_FALSE(r.mesh.textures.empty());
  EXPECT_EQ(r.mesh.validate(), "");
  EXPECT_GE(r.info.geometricError, 0.0);
  std::vector<cv::Mat> pages;
  for (const auto& t : r.mesh.textures)
    pages.push_back(cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, const_cast<std::uint8_t*>(t.bytes.data())),
                                 cv::IMREAD_COLOR));
  // Sample each face's centroid UV: faces west of x=100 are red, the others blue.
  int checked = 0;
  for (std::size_t fi = 0; fi < r.mesh.triangleCount(); ++fi) {
    double cx = 0, u = 0, v = 0;
    for (int c = 0; c < 3; ++c) {
      const auto vi = r.mesh.indices[3 * fi + c];
      cx += r.mesh.positions[3 * vi] / 3;
      u += r.mesh.uvs[2 * vi] / 3.0;
      v += r.mesh.uvs[2 * vi + 1] / 3.0;
    }
    const cv::Mat& p = pages[r.mesh.faceTexture[fi]];
    const cv::Vec3b px = p.at<cv::Vec3b>(int(v * p.rows), int(u * p.cols));
    if (cx < 100) {
      EXPECT_GT(px[2], 200) << "red child at face " << fi;
    } else {
      EXPECT_GT(px[0], 200) << "blue child at face " << fi;
    }
    ++checked;
  }
  EXPECT_GT(checked, 0);
}

TEST(Lod, ParentTexelsAreAQuarterOfTheChildren) {
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 1, 1};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  for (int i = 0; i < 4; ++i) kids.push_back(child(parent.child(i), f, 4, {128, 128, 128}, 0.0));
  LodResult r = buildParent(parent, kids, f, mode("downscale"));
  ASSERT_FALSE(r.diagnostics.hasErrors());
  // 4 children x 64^2 halved to 32^2 (+ 2-texel gutter each side): 4 x 36^2 of content.
  EXPECT_GE(r.info.texels, 4u * 36 * 36);
  EXPECT_LT(r.info.texels, 4u * 64 * 64 / 2) << "the parent holds far fewer texels than its children";
}

INSTANTIATE_TEST_SUITE_P(Texture, LodModes, ::testing::Values("downscale", "rebuild"));

TEST(Lod, RebuildReachesTheTargetWhereSeamsWouldStall) {
  // Children whose every face is its own UV chart (chart soup): keeping seams cannot simplify,
  // rebuilding can.
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  for (int i = 0; i < 2; ++i) {
    auto k = child(parent.child(i), f, 12, {90, 160, 40}, 0.0);
    Mesh soup;
    const Mesh& g = k.second;
    for (std::size_t t = 0; t < g.triangleCount(); ++t)
      for (int c = 0; c < 3; ++c) {
        const auto v = g.indices[3 * t + c];
        soup.positions.insert(soup.positions.end(), {g.positions[3 * v], g.positions[3 * v + 1], g.positions[3 * v + 2]});
        // Each face samples its own small square of the texture: a distinct chart.
        soup.uvs.push_back(float(double(t % 16) / 16.0 + 0.02 * c));
        soup.uvs.push_back(float(double(t / 16 % 16) / 16.0 + 0.02 * (c == 2)));
        soup.indices.push_back(std::uint32_t(soup.vertexCount() - 1));
      }
    soup.faceTexture.assign(soup.triangleCount(), 0);
    soup.textures = g.textures;
    k.second = std::move(soup);
    kids.push_back(std::move(k));
  }
  const double in = double(kids[0].second.triangleCount() + kids[1].second.triangleCount());
  LodResult down = buildParent(parent, kids, f, mode("downscale"));
  LodResult rebuilt = buildParent(parent, kids, f, mode("rebuild"));
  ASSERT_FALSE(down.diagnostics.hasErrors());
  ASSERT_FALSE(rebuilt.diagnostics.hasErrors()) << rebuilt.diagnostics.summary();
  EXPECT_GT(double(down.mesh.triangleCount()) / in, 0.9) << "chart soup stalls the seam-keeping simplifier";
  EXPECT_LT(double(rebuilt.mesh.triangleCount()) / in, 0.3) << "rebuild reaches the 25% target";
}

// ---- honest geometric error (issue 6 item 2) -------------------------------------------------

namespace {
/// An n x n grid over [x0, x0+size]^2 at height z(x, y), no texture.
template <class Height>
Mesh plainGrid(double x0, double y0, double size, int n, Height z) {
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = x0 + size * i / n, y = y0 + size * j / n;
      m.positions.insert(m.positions.end(), {x, y, z(i, j)});
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {kNoTexture, kNoTexture});
    }
  return m;
}
}  // namespace

TEST(Hausdorff, KnownDistancesBothWays) {
  const Mesh flat = plainGrid(0, 0, 10, 20, [](int, int) { return 0.0; });
  const Mesh lifted = plainGrid(0, 0, 10, 7, [](int, int) { return 0.4; });
  const HausdorffResult h = sampledHausdorff(lifted, flat, 5000, 7);
  EXPECT_NEAR(h.forward.max, 0.4, 1e-6);
  EXPECT_NEAR(h.backward.max, 0.4, 1e-6);
  EXPECT_NEAR(h.forward.mean, 0.4, 1e-6);
  EXPECT_EQ(h.forward.samples, 5000u + 64u) << "area samples plus every vertex";
  // A 3 m spike on one vertex: far from the flat mesh one way (its tip), not the other.
  const Mesh spike = plainGrid(0, 0, 10, 20, [](int i, int j) { return i == 10 && j == 10 ? 3.0 : 0.0; });
  const HausdorffResult s = sampledHausdorff(spike, flat, 2000, 7);
  EXPECT_NEAR(s.forward.max, 3.0, 1e-9) << "the tip is a vertex: always sampled";
  EXPECT_EQ(s.forward.worst, (std::array<double, 3>{5.0, 5.0, 3.0})) << "and reported where it is";
  EXPECT_LT(s.backward.max, 0.5);
  EXPECT_NEAR(s.value(), 3.0, 1e-9);
  // Deterministic.
  const HausdorffResult again = sampledHausdorff(spike, flat, 2000, 7);
  EXPECT_EQ(again.forward.max, s.forward.max);
  EXPECT_EQ(again.backward.max, s.backward.max);
  EXPECT_EQ(again.backward.mean, s.backward.mean);
  // Empty target: infinitely far.
  EXPECT_TRUE(std::isinf(sampledDistance(flat, Mesh{}, 10, 1).max));
}

TEST_P(LodModes, GeometricErrorBoundsTheMeasuredDistanceToTheChildren) {
  // Children with 4 m towers (one vertex each): simplification flattens or keeps them, and the
  // declared error must cover whatever it did, on top of the children's own errors.
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  for (int c = 0; c < 4; ++c) {
    auto k = child(parent.child(c), f, 24, {90, 90, 90}, 0.1 * c);
    // Raise a few vertices into towers.
    for (std::size_t v = 0; v < k.second.vertexCount(); v += 97) k.second.positions[3 * v + 2] += 4.0;
    kids.push_back(std::move(k));
  }
  Mesh merged;
  for (const auto& k : kids) merged.append(Mesh(k.second));
  LodResult r = buildParent(parent, kids, f, mode(GetParam()));
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  const double childErr = 0.3;
  EXPECT_GE(r.info.geometricError, childErr + r.hausdorff.value()) << "safety factor >= 1";
  EXPECT_GT(r.hausdorff.value(), 0.0);
  EXPECT_GT(r.hausdorff.forward.samples, 20000u);
  // An independent re-measurement (other seed, 4x the samples) stays within the declared error.
  const HausdorffResult check = sampledHausdorff(r.mesh, merged, 200000, 12345);
  EXPECT_LE(childErr + check.value(), r.info.geometricError)
      << "declared " << r.info.geometricError << ", measured " << check.forward.max << " / " << check.backward.max;
  // Leaves keep their 0; a parent of an empty merge inherits the children's error.
  std::vector<std::pair<NodeInfo, Mesh>> none;
  NodeInfo emptyChild;
  emptyChild.key = parent.child(0);
  emptyChild.geometricError = 0.7;
  none.push_back({emptyChild, Mesh{}});
  EXPECT_EQ(buildParent(parent, none, f, mode(GetParam())).info.geometricError, 0.7);
}

// The second pass: a coarse plane over a fine one with a 1 m square hole. The plane's farthest
// points from the fine surface are the few over the hole's middle (0.5 m from its rim); the
// uniform points come near them only by chance, the second pass gets there on the faces over the
// hole (mean shortfall over 8 seeds below a third of the uniform pass alone), the same in both
// modes.
TEST(Hausdorff, SecondPassFindsTheFarSpot) {
  Mesh holed = plainGrid(0, 0, 10, 40, [](int, int) { return 0.0; });
  {
    std::vector<std::uint32_t> kept;
    for (std::size_t t = 0; t < holed.triangleCount(); ++t) {
      const std::size_t cell = t / 2;
      const std::size_t i = cell % 40, j = cell / 40;
      if (i >= 18 && i < 22 && j >= 18 && j < 22) continue;
      kept.insert(kept.end(), holed.indices.begin() + std::ptrdiff_t(3 * t), holed.indices.begin() + std::ptrdiff_t(3 * t + 3));
    }
    holed.indices = kept;
    holed.faceTexture.assign(kept.size() / 3, kNoTexture);
  }
  const Mesh plane = plainGrid(0, 0, 10, 5, [](int, int) { return 0.0; });
  double uniformShort = 0, bothShort = 0;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    const SampledDistance d = sampledDistance(plane, holed, 2000, seed, /*maxOnly=*/true);
    EXPECT_LE(d.max, 0.5 + 1e-9);
    EXPECT_GE(d.max, d.uniformMax);
    EXPECT_EQ(d.refined, 2000u);
    uniformShort += 0.5 - d.uniformMax;
    bothShort += 0.5 - d.max;
    const SampledDistance full = sampledDistance(plane, holed, 2000, seed);
    EXPECT_EQ(full.max, d.max) << "seed " << seed;
    EXPECT_EQ(full.worst, d.worst);
  }
  EXPECT_LT(bothShort, uniformShort / 3) << "mean shortfall from 0.5 m: uniform pass " << uniformShort / 8 << ", with the second "
                                         << bothShort / 8;
}

// maxOnly (what buildParent measures): the same max and worst as measuring every sample, bit for
// bit, on bumpy meshes at several sample counts and seeds, with most samples skipped.
TEST(Hausdorff, MaxOnlyEqualsTheFullMeasurement) {
  const Mesh bumpy = plainGrid(0, 0, 10, 40, [](int i, int j) { return 0.3 * std::sin(0.7 * i) * std::cos(0.45 * j); });
  const Mesh coarse = plainGrid(0.05, -0.03, 9.9, 9, [](int i, int j) { return 0.1 * std::sin(2.1 * i + j); });
  const Mesh spike = plainGrid(0, 0, 10, 20, [](int i, int j) { return i == 10 && j == 10 ? 3.0 : 0.01 * (i % 3); });
  const std::vector<std::pair<const Mesh*, const Mesh*>> pairs{{&bumpy, &coarse}, {&coarse, &bumpy}, {&spike, &bumpy},
                                                               {&bumpy, &spike}, {&bumpy, &bumpy}};
  for (const auto& pr : pairs)
    for (const std::size_t samples : {std::size_t(100), std::size_t(5000), std::size_t(40000)})
      for (const std::uint64_t seed : {1ull, 7ull, 12345ull}) {
        const SampledDistance full = sampledDistance(*pr.first, *pr.second, samples, seed);
        const SampledDistance fast = sampledDistance(*pr.first, *pr.second, samples, seed, /*maxOnly=*/true);
        EXPECT_EQ(fast.max, full.max) << samples << " samples, seed " << seed;
        EXPECT_EQ(fast.worst, full.worst) << samples << " samples, seed " << seed;
        EXPECT_EQ(fast.samples, full.samples);
        EXPECT_EQ(full.exact, full.samples);
        EXPECT_LE(fast.exact, fast.samples);
        EXPECT_TRUE(std::isnan(fast.mean));
        if (samples == 40000 && pr.first != pr.second) {
          EXPECT_LT(fast.exact, fast.samples / 4) << "most samples skipped";
        }
      }
  const HausdorffResult h = sampledHausdorff(spike, bumpy, 3000, 9, /*maxOnly=*/true);
  const HausdorffResult g = sampledHausdorff(spike, bumpy, 3000, 9);
  EXPECT_EQ(h.value(), g.value());
  EXPECT_TRUE(std::isinf(sampledDistance(bumpy, Mesh{}, 10, 1, true).max));
}

// Measurement (not part of CI): the whole production5 pyramid built in memory with buildParent,
// per level the declared errors and the time the Hausdorff measurement takes out of buildParent.
// CITYLOD_LOD_MEASURE=1 ./test_lod --gtest_filter=Lod.MeasureProduction5Pyramid
TEST(Lod, MeasureProduction5Pyramid) {
  if (!std::getenv("CITYLOD_LOD_MEASURE")) GTEST_SKIP() << "set CITYLOD_LOD_MEASURE=1";
  IngestOptions io;
  const IngestPlan plan = planInput(std::string(CITYLOD_DATA_DIR) + "/cc-osgb-production5", io);
  ASSERT_FALSE(plan.sources.empty()) << plan.diagnostics.summary();
  std::map<TileKey, std::pair<NodeInfo, Mesh>> level;
  for (const auto& src : plan.sources) {
    IngestResult res = readTile(src, plan, io);
    ASSERT_FALSE(res.diagnostics.hasErrors()) << res.diagnostics.summary();
    NodeInfo n;
    n.key = src.key;
    n.triangles = res.mesh.triangleCount();
    n.sourceTriangles = n.triangles;
    n.contentBounds = n.subtreeBounds = res.mesh.bounds();
    level[src.key] = {n, std::move(res.mesh)};
  }
  LodOptions o;
  for (int l = plan.frame.leafLevel - 1; l >= 0; --l) {
    std::map<TileKey, std::vector<std::pair<NodeInfo, Mesh>>> groups;
    for (auto& [k, v] : level) groups[k.parent()].push_back(std::move(v));
    level.clear();
    double build = 0, haus = 0, emin = 1e300, emax = 0;
    for (auto& [pk, kids] : groups) {
      const auto t0 = std::chrono::steady_clock::now();
      LodResult r = buildParent(pk, std::move(kids), plan.frame, o);
      build += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      haus += r.hausdorffSeconds;
      ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
      emin = std::min(emin, r.info.geometricError);
      emax = std::max(emax, r.info.geometricError);
      std::printf("L%d %s: %zu tris, parent->children %.3f m, children->parent %.3f m, declared %.3f m, %.2f s of %.2f s\n",
                  l, pk.name().c_str(), r.mesh.triangleCount(), r.hausdorff.forward.max, r.hausdorff.backward.max,
                  r.info.geometricError, r.hausdorffSeconds,
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      // Where the worst children -> parent sample lies: metres inside the footprint, height.
      const auto fp = plan.frame.footprint(pk);
      const auto& w = r.hausdorff.backward.worst;
      const double inside = std::min({w[0] - fp[0], fp[2] - w[0], w[1] - fp[1], fp[3] - w[1]});
      std::printf("    worst children->parent sample at %.2f m inside the footprint, z %.1f m (node z %.1f .. %.1f m)\n",
                  inside, w[2], r.info.contentBounds.min[2], r.info.contentBounds.max[2]);
      level[pk] = {r.info, std::move(r.mesh)};
    }
    std::printf("level %d: %zu nodes, declared %.3f .. %.3f m, Hausdorff %.2f s of buildParent %.2f s\n", l,
                groups.size(), emin, emax, haus, build);
  }
}

// A side with no node across it (freeSides: the tree's outer edge, or no input there) is
// simplified like any open border; the others keep every vertex.
TEST(Lod, FreeSidesSimplifyTheOutlineOthersStayLocked) {
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  kids.push_back(child(parent.child(0), f, 16, {0, 0, 255}, 0.0));
  kids.push_back(child(parent.child(1), f, 16, {0, 255, 0}, 0.0));
  LodOptions o = mode("rebuild");
  o.targetRatio = 0.02;  // below what the locked sides allow
  auto count = [](const Mesh& m, int axis, double v) {  // positions on the line
    std::set<std::pair<double, double>> at;
    for (std::size_t i = 0; i < m.vertexCount(); ++i)
      if (m.positions[3 * i + std::size_t(axis)] == v) at.insert({m.positions[3 * i], m.positions[3 * i + 1]});
    return at.size();
  };
  const LodResult locked = buildParent(parent, kids, f, o);
  const LodResult freed = buildParent(parent, kids, f, o, 1 | 4);  // west (x = 0) and south (y = 0) free
  ASSERT_FALSE(freed.diagnostics.hasErrors()) << freed.diagnostics.summary();
  EXPECT_EQ(freed.mesh.validate(), "");
  EXPECT_EQ(count(locked.mesh, 1, 0.0), 33u) << "south side, locked: every vertex of both children";
  EXPECT_LT(count(freed.mesh, 1, 0.0), 8u) << "south side, free: a straight line needs few";
  EXPECT_LT(count(freed.mesh, 0, 0.0), 5u) << "west side, free";
  EXPECT_EQ(count(freed.mesh, 0, 200.0), 17u) << "east side: a neighbour may be there, locked";
  EXPECT_LT(freed.mesh.triangleCount(), locked.mesh.triangleCount());
}

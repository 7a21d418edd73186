// Closest-point and ray queries with Embree 3 (rtcPointQuery with a per-triangle callback, as
// in Embree's closest_point tutorial; rtcIntersect1), and bilinear texture lookup.
#include "stages/retexture/surface_query.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include <embree3/rtcore.h>
#include <opencv2/imgcodecs.hpp>
#include <tbb/parallel_for.h>

namespace citylod::retex {

namespace {

inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

struct QueryData {
  const Mesh* mesh;
  const double* centre;
  const double* p;  // query point, dataset frame (double)
  SurfaceHit hit;
  const std::uint32_t* tags = nullptr;  // when set: only faces with tags[f] == tag
  std::uint32_t tag = 0;
};

/// A squared lower bound of the distance from p to the triangle abc: the distance to its
/// bounding box, slightly shrunk so that it stays below the distance closestOnTriangle gives
/// (rounding) by far: a face whose bound exceeds the best distance so far cannot be closer.
inline double boxLowerBound2(const double* p, const double* a, const double* b, const double* c) {
  double s = 0;
  for (int k = 0; k < 3; ++k) {
    const double lo = std::min(a[k], std::min(b[k], c[k])), hi = std::max(a[k], std::max(b[k], c[k]));
    const double x = lo - p[k] > 0 ? lo - p[k] : (p[k] - hi > 0 ? p[k] - hi : 0.0);
    s += x * x;
  }
  return s;
}

/// The float just above x (x >= 0 and finite; std::nextafter(x, FLT_MAX) without the libm call).
inline float floatAbove(float x) {
  if (!(x < std::numeric_limits<float>::max())) return std::nextafter(x, std::numeric_limits<float>::max());
  std::uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  if (u == 0x80000000u) u = 0;  // -0: the next float up from +0 is the same as from -0
  ++u;
  std::memcpy(&x, &u, sizeof u);
  return x;
}

/// True when face f cannot be closer to q->p than the best so far (nor tie with it): the box
/// bound, with a margin of a micrometre plus 1e-9 relative over the rounding of both distances.
inline bool cannotImprove(const QueryData* q, const double* a, const double* b, const double* c) {
  const double best = q->hit.distance;
  if (!(best < std::numeric_limits<double>::infinity())) return false;
  const double m = best * (1 + 1e-9) + 1e-6;
  return boxLowerBound2(q->p, a, b, c) > m * m;
}

bool pointQueryCallback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<QueryData*>(args->userPtr);
  const std::uint32_t f = args->primID;
  if (q->tags && q->tags[f] != q->tag) return false;
  const auto* I = &q->mesh->indices[3 * std::size_t(f)];
  const double* a = &q->mesh->positions[3 * std::size_t(I[0])];
  const double* b = &q->mesh->positions[3 * std::size_t(I[1])];
  const double* c = &q->mesh->positions[3 * std::size_t(I[2])];
  if (cannotImprove(q, a, b, c)) return false;  // the result is the same without the exact test
  const auto bc = closestOnTriangle(q->p, a, b, c);
  double d2 = 0;
  for (int k = 0; k < 3; ++k) {
    const double x = (1 - bc[0] - bc[1]) * a[k] + bc[0] * b[k] + bc[1] * c[k] - q->p[k];
    d2 += x * x;
  }
  const double d = std::sqrt(d2);
  // Ties (shared edges/vertices) go to the lower face id, so results do not depend on the
  // BVH traversal order.
  if (d < q->hit.distance || (d == q->hit.distance && f < q->hit.face)) {
    q->hit.face = f;
    q->hit.b1 = bc[0];
    q->hit.b2 = bc[1];
    q->hit.distance = d;
    if (float(d) < args->query->radius) {
      args->query->radius = floatAbove(float(d));
      return true;
    }
  }
  return false;
}

/// anyWithin(): stops at the first face closer than `limit`.
struct AnyData {
  const Mesh* mesh;
  const double* p;
  double limit;
  std::uint32_t face = kNoTexture;
};

bool anyWithinCallback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<AnyData*>(args->userPtr);
  if (q->face != kNoTexture) return false;
  const auto* I = &q->mesh->indices[3 * std::size_t(args->primID)];
  const double* a = &q->mesh->positions[3 * std::size_t(I[0])];
  const double* b = &q->mesh->positions[3 * std::size_t(I[1])];
  const double* c = &q->mesh->positions[3 * std::size_t(I[2])];
  const double m = q->limit * (1 + 1e-9) + 1e-6;
  if (boxLowerBound2(q->p, a, b, c) > m * m) return false;
  const auto bc = closestOnTriangle(q->p, a, b, c);
  double d2 = 0;
  for (int k = 0; k < 3; ++k) {
    const double x = (1 - bc[0] - bc[1]) * a[k] + bc[0] * b[k] + bc[1] * c[k] - q->p[k];
    d2 += x * x;
  }
  if (!(std::sqrt(d2) < q->limit)) return false;
  q->face = args->primID;
  args->query->radius = std::numeric_limits<float>::min();  // prune the rest of the traversal
  return true;
}

}  // namespace

EdgeBand::EdgeBand(const double P[3][3], double radius) {
  const double area2 = (P[1][0] - P[0][0]) * (P[2][1] - P[0][1]) - (P[2][0] - P[0][0]) * (P[1][1] - P[0][1]);
  // Thin or degenerate triangles (and NaN): no shortcut, every texel takes the exact test.
  double longest = 0;
  for (int i = 0; i < 3; ++i) {
    const double* a = P[i];
    const double* b = P[(i + 1) % 3];
    longest = std::max(longest, std::sqrt((b[0] - a[0]) * (b[0] - a[0]) + (b[1] - a[1]) * (b[1] - a[1])));
  }
  if (!(std::abs(area2) > 0.05 * longest) || !(longest < 1e5) || !(radius >= 0)) return;
  const double sgn = area2 > 0 ? 1.0 : -1.0;
  for (int i = 0; i < 3; ++i) {
    const double* a = P[i];
    const double* b = P[(i + 1) % 3];
    const double ex = b[0] - a[0], ey = b[1] - a[1];
    const double len = std::sqrt(ex * ex + ey * ey);
    // e(p) = sgn * cross(b - a, p - a) / |b - a|: signed distance to the edge's line, > 0 inside.
    nx_[i] = -sgn * ey / len;
    ny_[i] = sgn * ex / len;
    c_[i] = -(nx_[i] * a[0] + ny_[i] * a[1]);
  }
  // Margins far above the rounding of these distances and of closestOnTriangle's (triangles
  // at least 0.05 texel high and under 1e5 texels long): inside by more than kIn is inside;
  // outside one edge's line by more than radius + kOut is farther than radius from the triangle.
  constexpr double kIn = 1e-6, kOut = 1e-6;
  in_ = kIn;
  out_ = -(radius + kOut);
  valid_ = true;
}

namespace {

/// One pull step of pull-push: the coarse level (premultiplied colour + weight, (W+1)/2 x (H+1)/2)
/// of a fine level read by fine(x, y, r, g, b) -> weight; each coarse texel sums its (up to) 2 x 2
/// fine texels in row-major order. Then pull-push of the coarse level itself (pushPull).
template <class Fine>
void pullLevel(int W, int H, const Fine& fine, std::vector<float>& crgb, std::vector<float>& cw) {
  const int w2 = (W + 1) / 2, h2 = (H + 1) / 2;
  crgb.assign(std::size_t(w2) * std::size_t(h2) * 3, 0.f);
  cw.assign(std::size_t(w2) * std::size_t(h2), 0.f);
  for (int y2 = 0; y2 < h2; ++y2) {
    const int ya = 2 * y2, yn = std::min(2, H - ya);
    for (int x2 = 0; x2 < w2; ++x2) {
      const int xa = 2 * x2, xn = std::min(2, W - xa);
      float sw = 0.f, s0 = 0.f, s1 = 0.f, s2 = 0.f;
      for (int dy = 0; dy < yn; ++dy)
        for (int dx = 0; dx < xn; ++dx) {
          float r, g, b;
          const float wi = fine(xa + dx, ya + dy, r, g, b);
          sw += wi;
          s0 += r * wi;
          s1 += g * wi;
          s2 += b * wi;
        }
      const std::size_t j = std::size_t(y2) * std::size_t(w2) + std::size_t(x2);
      if (sw > 0) {
        s0 /= sw;
        s1 /= sw;
        s2 /= sw;
        sw = std::min(1.f, sw);
      }
      cw[j] = sw;
      crgb[3 * j] = s0;
      crgb[3 * j + 1] = s1;
      crgb[3 * j + 2] = s2;
    }
  }
  pushPull(crgb, cw, w2, h2);
}

/// One push step: for every fine texel (x, y) to fill, `put(x, y, c)` gets the colour bilinear from
/// the coarse level (centres at (2j+1)/2 in fine texels). The sample columns and weights depend on
/// x only (rows on y).
template <class Fill, class Put>
void pushLevel(int W, int H, const std::vector<float>& crgb, const Fill& fill, const Put& put) {
  const int w2 = (W + 1) / 2, h2 = (H + 1) / 2;
  std::vector<int> colA(static_cast<std::size_t>(W)), colB(static_cast<std::size_t>(W));
  std::vector<float> colW(static_cast<std::size_t>(W));
  for (int x = 0; x < W; ++x) {
    const double cx = (x + 0.5) / 2 - 0.5;
    colA[std::size_t(x)] = std::clamp(int(std::floor(cx)), 0, w2 - 1);
    colB[std::size_t(x)] = std::min(colA[std::size_t(x)] + 1, w2 - 1);
    colW[std::size_t(x)] = float(std::clamp(cx - std::floor(cx), 0.0, 1.0));
  }
  for (int y = 0; y < H; ++y) {
    const double cy = (y + 0.5) / 2 - 0.5;
    const int ya = std::clamp(int(std::floor(cy)), 0, h2 - 1), yb = std::min(ya + 1, h2 - 1);
    const float ay = float(std::clamp(cy - std::floor(cy), 0.0, 1.0));
    const float* ra = &crgb[3 * std::size_t(ya) * std::size_t(w2)];
    const float* rb = &crgb[3 * std::size_t(yb) * std::size_t(w2)];
    for (int x = 0; x < W; ++x) {
      if (!fill(x, y)) continue;
      const std::size_t xa = 3 * std::size_t(colA[std::size_t(x)]), xb = 3 * std::size_t(colB[std::size_t(x)]);
      const float ax = colW[std::size_t(x)];
      float c[3];
      for (std::size_t k = 0; k < 3; ++k)
        c[k] = (ra[xa + k] * (1 - ax) + ra[xb + k] * ax) * (1 - ay) + (rb[xa + k] * (1 - ax) + rb[xb + k] * ax) * ay;
      put(x, y, c);
    }
  }
}

}  // namespace

/// Fills texels of weight 0 by pull-push over a mip pyramid (premultiplied colour + weight).
/// Loops arranged for speed; every float operation is the one of the plain per-texel version,
/// in the same order, so the result is the same to the bit.
void pushPull(std::vector<float>& rgb, std::vector<float>& w, int W, int H) {
  if (W <= 1 && H <= 1) return;
  std::vector<float> crgb, cw;
  pullLevel(W, H, [&](int x, int y, float& r, float& g, float& b) {
    const std::size_t i = std::size_t(y) * std::size_t(W) + std::size_t(x);
    r = rgb[3 * i], g = rgb[3 * i + 1], b = rgb[3 * i + 2];
    return w[i];
  }, crgb, cw);
  pushLevel(W, H, crgb, [&](int x, int y) { return w[std::size_t(y) * std::size_t(W) + std::size_t(x)] < 1; },
            [&](int x, int y, const float* c) {
              const std::size_t i = std::size_t(y) * std::size_t(W) + std::size_t(x);
              const float a = 1 - w[i];
              for (std::size_t k = 0; k < 3; ++k) rgb[3 * i + k] = rgb[3 * i + k] * w[i] + a * c[k];
              w[i] = 1;
            });
}

std::array<double, 2> closestOnTriangle(const double* p, const double* a, const double* b, const double* c) {
  const double ab[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
  const double ac[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  const double ap[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
  const double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
  if (d1 <= 0 && d2 <= 0) return {0, 0};
  const double bp[3] = {p[0] - b[0], p[1] - b[1], p[2] - b[2]};
  const double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
  if (d3 >= 0 && d4 <= d3) return {1, 0};
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return {v, 0};
  }
  const double cp[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
  const double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
  if (d6 >= 0 && d5 <= d6) return {0, 1};
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return {0, w};
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {1 - w, w};
  }
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0)) return {0, 0};  // degenerate triangle
  const double inv = 1.0 / denom;
  return {vb * inv, vc * inv};
}

SurfaceIndex::SurfaceIndex(const Mesh& mesh) : mesh_(mesh) {
  const Box3 b = mesh.bounds();
  if (!b.empty()) centre_ = b.center();
  RTCDevice dev = rtcNewDevice(nullptr);
  if (!dev) {
    error_ = "Embree device could not be created";
    return;
  }
  device_ = dev;
  RTCScene scene = rtcNewScene(dev);
  rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_HIGH);
  const std::size_t nv = mesh.vertexCount(), nf = mesh.triangleCount();
  RTCGeometry geom = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vb = static_cast<float*>(
      rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), std::max<std::size_t>(nv, 1)));
  auto* ib = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                            3 * sizeof(unsigned), nf));
  if (!vb || (nf && !ib)) {
    error_ = "Embree buffers could not be allocated";
    rtcReleaseGeometry(geom);
    rtcReleaseScene(scene);
    return;
  }
  for (std::size_t v = 0; v < nv; ++v)
    for (int k = 0; k < 3; ++k) vb[3 * v + k] = float(mesh.positions[3 * v + k] - centre_[k]);
  for (std::size_t i = 0; i < 3 * nf; ++i) ib[i] = mesh.indices[i];
  rtcCommitGeometry(geom);
  rtcAttachGeometry(scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(scene);
  scene_ = scene;
}

SurfaceIndex::~SurfaceIndex() {
  if (scene_) rtcReleaseScene(static_cast<RTCScene>(scene_));
  if (device_) rtcReleaseDevice(static_cast<RTCDevice>(device_));
}

SurfaceHit SurfaceIndex::closest(const std::array<double, 3>& p, double maxDistance) const {
  return closestTagged(p, maxDistance, nullptr, 0);
}

SurfaceHit SurfaceIndex::closestTagged(const std::array<double, 3>& p, double maxDistance, const std::uint32_t* tags,
                                       std::uint32_t tag) const {
  QueryData qd{&mesh_, centre_.data(), p.data(), {}, tags, tag};
  qd.hit.distance = std::numeric_limits<double>::infinity();
  if (!scene_ || mesh_.triangleCount() == 0) return SurfaceHit{};
  RTC_ALIGN(16) RTCPointQuery q;
  q.x = float(p[0] - centre_[0]);
  q.y = float(p[1] - centre_[1]);
  q.z = float(p[2] - centre_[2]);
  q.time = 0;
  q.radius = std::isfinite(maxDistance) ? float(maxDistance) : std::numeric_limits<float>::infinity();
  RTCPointQueryContext ctx;
  rtcInitPointQueryContext(&ctx);
  rtcPointQuery(static_cast<RTCScene>(scene_), &q, &ctx, pointQueryCallback, &qd);
  if (qd.hit.distance > maxDistance) return SurfaceHit{};
  return qd.hit;
}

double SurfaceIndex::distanceToFace(const std::array<double, 3>& p, std::uint32_t f) const {
  const auto* I = &mesh_.indices[3 * std::size_t(f)];
  const double* a = &mesh_.positions[3 * std::size_t(I[0])];
  const double* b = &mesh_.positions[3 * std::size_t(I[1])];
  const double* c = &mesh_.positions[3 * std::size_t(I[2])];
  const auto bc = closestOnTriangle(p.data(), a, b, c);
  double d2 = 0;
  for (int k = 0; k < 3; ++k) {
    const double x = (1 - bc[0] - bc[1]) * a[k] + bc[0] * b[k] + bc[1] * c[k] - p[std::size_t(k)];
    d2 += x * x;
  }
  return std::sqrt(d2);
}

std::uint32_t SurfaceIndex::anyWithin(const std::array<double, 3>& p, double limit) const {
  if (!scene_ || mesh_.triangleCount() == 0 || !(limit > 0)) return kNoTexture;
  AnyData ad{&mesh_, p.data(), limit};
  RTC_ALIGN(16) RTCPointQuery q;
  q.x = float(p[0] - centre_[0]);
  q.y = float(p[1] - centre_[1]);
  q.z = float(p[2] - centre_[2]);
  q.time = 0;
  // The query sphere a little larger than `limit` (float rounding of the BVH's boxes): a face
  // closer than limit is never culled; the callback tests the exact distance.
  q.radius = std::isfinite(limit) ? float(limit * (1 + 1e-6) + 1e-4) : std::numeric_limits<float>::infinity();
  RTCPointQueryContext ctx;
  rtcInitPointQueryContext(&ctx);
  rtcPointQuery(static_cast<RTCScene>(scene_), &q, &ctx, anyWithinCallback, &ad);
  return ad.face;
}

SurfaceHit SurfaceIndex::ray(const std::array<double, 3>& org, const std::array<double, 3>& dir, double tfar) const {
  SurfaceHit h;
  if (!scene_) return h;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  rh.ray.org_x = float(org[0] - centre_[0]);
  rh.ray.org_y = float(org[1] - centre_[1]);
  rh.ray.org_z = float(org[2] - centre_[2]);
  rh.ray.dir_x = float(dir[0]);
  rh.ray.dir_y = float(dir[1]);
  rh.ray.dir_z = float(dir[2]);
  rh.ray.tnear = 0;
  rh.ray.tfar = float(tfar);
  rh.ray.time = 0;
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.id = 0;
  rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(static_cast<RTCScene>(scene_), &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return h;
  h.face = rh.hit.primID;
  h.b1 = double(rh.hit.u);
  h.b2 = double(rh.hit.v);
  h.t = double(rh.ray.tfar);
  h.distance = double(rh.ray.tfar) * std::sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
  return h;
}

namespace {

/// pushPull() of an 8-bit BGR image whose texels of keep[i] == 0 are to be filled (weights 1 and
/// 0), the filled texels rounded back to bytes: the same floats as converting the image to
/// float, pushPull and roundToByte of every filled texel, without the full-size float copies
/// (the top level's pull reads the bytes, its push writes them). Returns the texels filled.
std::size_t pushPullImage(cv::Mat& img, const std::vector<std::uint8_t>& keep) {
  const int W = img.cols, H = img.rows;
  std::size_t filled = 0;
  for (const std::uint8_t k : keep) filled += k ? 0 : 1;
  if (W <= 1 && H <= 1) return filled;  // pushPull leaves it as it is
  std::vector<float> crgb, cw;
  pullLevel(W, H, [&](int x, int y, float& r, float& g, float& b) {
    const std::uint8_t* row = img.ptr<std::uint8_t>(y);
    r = float(row[3 * x]), g = float(row[3 * x + 1]), b = float(row[3 * x + 2]);
    return keep[std::size_t(y) * std::size_t(W) + std::size_t(x)] ? 1.f : 0.f;
  }, crgb, cw);
  // pushPull's rgb * w + (1 - w) * c with w = 0 is c exactly.
  pushLevel(W, H, crgb, [&](int x, int y) { return !keep[std::size_t(y) * std::size_t(W) + std::size_t(x)]; },
            [&](int x, int y, const float* c) {
              std::uint8_t* row = img.ptr<std::uint8_t>(y);
              for (int k = 0; k < 3; ++k) row[3 * x + k] = roundToByte(c[k]);
            });
  return filled;
}

}  // namespace

TextureSampler::TextureSampler(const Mesh& mesh, Diagnostics& diagnostics, bool fillPadding, double keepRadius)
    : mesh_(mesh) {
  images_.resize(mesh.textures.size());
  for (std::size_t t = 0; t < mesh.textures.size(); ++t) {
    const auto& tex = mesh.textures[t];
    try {
      if (!tex.bytes.empty())
        images_[t] = cv::imdecode(cv::Mat(1, int(tex.bytes.size()), CV_8U, const_cast<std::uint8_t*>(tex.bytes.data())),
                                  cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
      images_[t].release();
    }
    if (images_[t].empty()) diagnostics.error("", "texture " + std::to_string(t) + " cannot be decoded");
  }
  if (!fillPadding || !mesh.hasUvs() || mesh.faceTexture.empty()) return;
  filled_.assign(images_.size(), 0);
  std::vector<std::vector<std::uint32_t>> facesOf(images_.size());
  for (std::size_t f = 0; f < mesh.triangleCount(); ++f)
    if (mesh.faceTexture[f] < images_.size()) facesOf[mesh.faceTexture[f]].push_back(std::uint32_t(f));
  tbb::parallel_for(std::size_t(0), images_.size(), [&](std::size_t t) {
    cv::Mat& img = images_[t];
    if (img.empty() || facesOf[t].empty()) return;
    const int W = img.cols, H = img.rows;
    std::vector<std::uint8_t> keep(std::size_t(W) * std::size_t(H), 0);  // texels a chart reads
    for (std::uint32_t f : facesOf[t]) {
      double P[3][3];
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = mesh.indices[3 * std::size_t(f) + std::size_t(k)];
        P[k][0] = double(mesh.uvs[2 * std::size_t(v)]) * W;
        P[k][1] = double(mesh.uvs[2 * std::size_t(v) + 1]) * H;
        P[k][2] = 0;
      }
      const double pad = std::ceil(keepRadius);
      const int x0 = std::max(0, int(std::floor(std::min({P[0][0], P[1][0], P[2][0]}) - pad)));
      const int x1 = std::min(W - 1, int(std::ceil(std::max({P[0][0], P[1][0], P[2][0]}) + pad)));
      const int y0 = std::max(0, int(std::floor(std::min({P[0][1], P[1][1], P[2][1]}) - pad)));
      const int y1 = std::min(H - 1, int(std::ceil(std::max({P[0][1], P[1][1], P[2][1]}) + pad)));
      if (double(x1 - x0) * double(y1 - y0) > 16e6) continue;  // broken UVs: leave as is
      const EdgeBand band(P, keepRadius);
      auto exactTest = [&](int x, int y, std::uint8_t& wt) {
        const double p[3] = {x + 0.5, y + 0.5, 0};
        const auto b = closestOnTriangle(p, P[0], P[1], P[2]);
        const double qx = (1 - b[0] - b[1]) * P[0][0] + b[0] * P[1][0] + b[1] * P[2][0] - p[0];
        const double qy = (1 - b[0] - b[1]) * P[0][1] + b[0] * P[1][1] + b[1] * P[2][1] - p[1];
        if (qx * qx + qy * qy < keepRadius * keepRadius) wt = 1;  // a texel the chart reads
      };
      for (int y = y0; y <= y1; ++y) {
        std::uint8_t* row = &keep[std::size_t(y) * std::size_t(W)];
        if (!band.valid()) {  // thin or degenerate: the exact test everywhere
          for (int x = x0; x <= x1; ++x)
            if (!row[x]) exactTest(x, y, row[x]);
          continue;
        }
        // Texel centres surely farther than keepRadius (outside the band's span) are skipped,
        // those surely inside (the inner span) kept, the others near the edges classified and,
        // where still undecided, take the exact test: the same outcome as the exact test alone.
        double lo = x0 + 0.5, hi = x1 + 0.5;
        if (!band.narrow(y + 0.5, lo, hi, true)) continue;
        const int xs = std::max(x0, int(std::ceil(lo - 0.5))), xe = std::min(x1, int(std::floor(hi - 0.5)));
        double ilo = lo, ihi = hi;
        int is = xe + 1, ie = xe;  // inner span [is, ie], empty by default
        if (band.narrow(y + 0.5, ilo, ihi, false)) {
          is = std::max(xs, int(std::ceil(ilo - 0.5)));
          ie = std::min(xe, int(std::floor(ihi - 0.5)));
        }
        for (int x = xs; x <= xe; ++x) {
          if (row[x]) continue;
          if (x >= is && x <= ie) {
            row[x] = 1;
            continue;
          }
          const int side = band.classify(x + 0.5, y + 0.5);
          if (side > 0) {
            row[x] = 1;
            continue;
          }
          if (side < 0) continue;
          exactTest(x, y, row[x]);
        }
      }
    }
    filled_[t] = pushPullImage(img, keep);
  });
}

void TextureSampler::sampleUv(std::uint32_t t, double u, double v, std::array<float, 3>& rgb) const {
  const cv::Mat& img = images_[t];
  if (img.empty()) {
    rgb = {0, 0, 0};
    return;
  }
  const double x = u * img.cols - 0.5, y = v * img.rows - 0.5;
  const double fx = std::floor(x), fy = std::floor(y);
  const int x0 = int(fx), y0 = int(fy);
  const float ax = float(x - fx), ay = float(y - fy);
  auto px = [&](int xi, int yi) {
    xi = std::clamp(xi, 0, img.cols - 1);
    yi = std::clamp(yi, 0, img.rows - 1);
    return img.ptr<std::uint8_t>(yi) + 3 * xi;
  };
  const std::uint8_t* p00 = px(x0, y0);
  const std::uint8_t* p10 = px(x0 + 1, y0);
  const std::uint8_t* p01 = px(x0, y0 + 1);
  const std::uint8_t* p11 = px(x0 + 1, y0 + 1);
  for (int k = 0; k < 3; ++k) {  // BGR -> RGB
    const float top = float(p00[k]) * (1 - ax) + float(p10[k]) * ax;
    const float bot = float(p01[k]) * (1 - ax) + float(p11[k]) * ax;
    rgb[std::size_t(2 - k)] = top * (1 - ay) + bot * ay;
  }
}

bool TextureSampler::sample(std::uint32_t face, double b1, double b2, std::array<float, 3>& rgb) const {
  return sampleFootprint(face, b1, b2, {0, 0, 0}, {0, 0, 0}, 1, rgb);
}

bool TextureSampler::sampleFootprint(std::uint32_t face, double b1, double b2, const std::array<double, 3>& ex,
                                     const std::array<double, 3>& ey, int maxTaps, std::array<float, 3>& rgb) const {
  const std::uint32_t t = mesh_.faceTexture.empty() ? kNoTexture : mesh_.faceTexture[face];
  if (t == kNoTexture || t >= images_.size() || mesh_.uvs.empty()) return false;
  const cv::Mat& img = images_[t];
  const auto* I = &mesh_.indices[3 * std::size_t(face)];
  const double b0 = 1 - b1 - b2;
  const float* ua = &mesh_.uvs[2 * std::size_t(I[0])];
  const float* ub = &mesh_.uvs[2 * std::size_t(I[1])];
  const float* uc = &mesh_.uvs[2 * std::size_t(I[2])];
  const double u = b0 * ua[0] + b1 * ub[0] + b2 * uc[0], v = b0 * ua[1] + b1 * ub[1] + b2 * uc[1];
  if (maxTaps <= 1 || img.empty()) {
    sampleUv(t, u, v, rgb);
    return true;
  }
  // The face's edges e1, e2 (3D) and their UVs in source texels: a 3D offset o in the face's
  // plane is o = e1 d1 + e2 d2 with (d1, d2) = G^-1 (e1.o, e2.o), G the Gram matrix; it moves
  // the texture point by T (d1, d2), T = [uv_b - uv_a, uv_c - uv_a] in texels.
  const double* pa = &mesh_.positions[3 * std::size_t(I[0])];
  const double* pb = &mesh_.positions[3 * std::size_t(I[1])];
  const double* pc = &mesh_.positions[3 * std::size_t(I[2])];
  double e1[3], e2[3];
  for (int k = 0; k < 3; ++k) {
    e1[k] = pb[k] - pa[k];
    e2[k] = pc[k] - pa[k];
  }
  const double g11 = e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2];
  const double g12 = e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2];
  const double g22 = e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2];
  const double det = g11 * g22 - g12 * g12;
  if (!(det > 1e-18 * g11 * g22)) {  // degenerate face (or NaN): one lookup
    sampleUv(t, u, v, rgb);
    return true;
  }
  const double W = img.cols, H = img.rows;
  const double T[2][2] = {{(double(ub[0]) - ua[0]) * W, (double(uc[0]) - ua[0]) * W},
                          {(double(ub[1]) - ua[1]) * H, (double(uc[1]) - ua[1]) * H}};
  auto toTexels = [&](const std::array<double, 3>& o, double out[2]) {
    const double r1 = e1[0] * o[0] + e1[1] * o[1] + e1[2] * o[2];
    const double r2 = e2[0] * o[0] + e2[1] * o[1] + e2[2] * o[2];
    const double d1 = (g22 * r1 - g12 * r2) / det, d2 = (g11 * r2 - g12 * r1) / det;
    out[0] = T[0][0] * d1 + T[0][1] * d2;
    out[1] = T[1][0] * d1 + T[1][1] * d2;
  };
  double jx[2], jy[2];  // the texel's sides in source texels
  toTexels(ex, jx);
  toTexels(ey, jy);
  const double side = std::max(std::hypot(jx[0], jx[1]), std::hypot(jy[0], jy[1]));
  if (!std::isfinite(side)) {
    sampleUv(t, u, v, rgb);
    return true;
  }
  const int n = std::clamp(int(std::lround(side)), 1, maxTaps);
  if (n == 1) {
    sampleUv(t, u, v, rgb);
    return true;
  }
  const double shrink = side > 2.0 * maxTaps ? 2.0 * maxTaps / side : 1.0;
  double acc[3] = {0, 0, 0};
  for (int iy = 0; iy < n; ++iy)
    for (int ix = 0; ix < n; ++ix) {
      const double ox = ((ix + 0.5) / n - 0.5) * shrink, oy = ((iy + 0.5) / n - 0.5) * shrink;
      std::array<float, 3> c{0, 0, 0};
      sampleUv(t, u + (jx[0] * ox + jy[0] * oy) / W, v + (jx[1] * ox + jy[1] * oy) / H, c);
      for (int k = 0; k < 3; ++k) acc[k] += c[std::size_t(k)];
    }
  for (int k = 0; k < 3; ++k) rgb[std::size_t(k)] = float(acc[k] / (n * n));
  return true;
}

}  // namespace citylod::retex

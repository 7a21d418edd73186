// Offscreen rasterizer of the fidelity metric; see raster.h. Half-space (edge function)
// rasterization of pixel centres as in Pineda, "A Parallel Algorithm for Polygon Rasterization"
// (SIGGRAPH 1988); perspective-correct attributes by interpolating a/z and 1/z linearly in screen
// space (Heckbert & Moreton 1991); trilinear mip-mapping (Williams, "Pyramidal Parametrics",
// SIGGRAPH 1983) with the level of detail from the texel footprint of one pixel step.
#include "tools/compare/raster.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>

namespace citylod::compare {

MipTexture buildMips(const std::uint8_t* rgba, int width, int height) {
  MipTexture m;
  if (width <= 0 || height <= 0) return m;
  m.width.push_back(width);
  m.height.push_back(height);
  m.levels.emplace_back(rgba, rgba + std::size_t(width) * std::size_t(height) * 4);
  while (m.width.back() > 1 || m.height.back() > 1) {
    const int pw = m.width.back(), ph = m.height.back();
    const int w = std::max(1, pw / 2), h = std::max(1, ph / 2);
    const std::vector<std::uint8_t>& src = m.levels.back();
    std::vector<std::uint8_t> dst(std::size_t(w) * std::size_t(h) * 4);
    for (int y = 0; y < h; ++y) {
      const int y0 = std::min(2 * y, ph - 1), y1 = std::min(2 * y + 1, ph - 1);
      for (int x = 0; x < w; ++x) {
        const int x0 = std::min(2 * x, pw - 1), x1 = std::min(2 * x + 1, pw - 1);
        for (int c = 0; c < 4; ++c) {
          const auto at = [&](int xx, int yy) { return unsigned(src[(std::size_t(yy) * std::size_t(pw) + std::size_t(xx)) * 4 + std::size_t(c)]); };
          dst[(std::size_t(y) * std::size_t(w) + std::size_t(x)) * 4 + std::size_t(c)] =
              std::uint8_t((at(x0, y0) + at(x1, y0) + at(x0, y1) + at(x1, y1) + 2) / 4);
        }
      }
    }
    m.width.push_back(w);
    m.height.push_back(h);
    m.levels.push_back(std::move(dst));
  }
  return m;
}

std::size_t Scene::triangles() const {
  std::size_t n = 0;
  for (const auto& c : chunks) n += c.indices.size() / 3;
  return n;
}

Box3 Scene::bounds() const {
  Box3 b;
  for (const auto& c : chunks) {
    if (c.indices.empty()) continue;
    const double lo[3] = {c.bmin[0] + origin[0], c.bmin[1] + origin[1], c.bmin[2] + origin[2]};
    const double hi[3] = {c.bmax[0] + origin[0], c.bmax[1] + origin[1], c.bmax[2] + origin[2]};
    b.extend(lo);
    b.extend(hi);
  }
  return b;
}

std::size_t addMesh(Scene& scene, const Mesh& mesh, const Mat4& frameFromMesh) {
  SceneChunk c;
  const std::size_t nv = mesh.vertexCount();
  c.positions.resize(nv * 3);
  c.bmin = {std::numeric_limits<float>::max(), std::numeric_limits<float>::max(), std::numeric_limits<float>::max()};
  c.bmax = {std::numeric_limits<float>::lowest(), std::numeric_limits<float>::lowest(), std::numeric_limits<float>::lowest()};
  for (std::size_t v = 0; v < nv; ++v) {
    const auto p = transformPoint(frameFromMesh, &mesh.positions[3 * v]);
    for (std::size_t k = 0; k < 3; ++k) {
      const float f = float(p[k] - scene.origin[k]);
      c.positions[3 * v + k] = f;
      c.bmin[k] = std::min(c.bmin[k], f);
      c.bmax[k] = std::max(c.bmax[k], f);
    }
  }
  if (mesh.hasUvs()) c.uvs = mesh.uvs;
  c.indices = mesh.indices;
  const std::uint32_t texBase = std::uint32_t(scene.textures.size());
  c.faceTexture.resize(mesh.triangleCount(), kNoTexture);
  std::vector<MipTexture> mips(mesh.textures.size());
  tbb::parallel_for(std::size_t(0), mesh.textures.size(), [&](std::size_t t) {
    const Texture& tex = mesh.textures[t];
    if (tex.bytes.empty()) return;
    cv::Mat img;
    try {
      img = cv::imdecode(cv::Mat(1, int(tex.bytes.size()), CV_8U, const_cast<std::uint8_t*>(tex.bytes.data())),
                         cv::IMREAD_COLOR);
    } catch (const cv::Exception&) {
      img = cv::Mat();
    }
    if (img.empty()) return;
    cv::Mat rgba;
    cv::cvtColor(img, rgba, cv::COLOR_BGR2RGBA);
    if (!rgba.isContinuous()) rgba = rgba.clone();
    mips[t] = buildMips(rgba.ptr<std::uint8_t>(), rgba.cols, rgba.rows);
  });
  std::size_t failed = 0;
  for (auto& m : mips) {
    if (m.empty()) ++failed;
    scene.textures.push_back(std::move(m));
  }
  if (mesh.hasUvs())
    for (std::size_t f = 0; f < mesh.triangleCount(); ++f) {
      const std::uint32_t t = f < mesh.faceTexture.size() ? mesh.faceTexture[f] : kNoTexture;
      if (t != kNoTexture && t < mesh.textures.size() && !scene.textures[texBase + t].empty())
        c.faceTexture[f] = texBase + t;
    }
  scene.chunks.push_back(std::move(c));
  return failed;
}

std::size_t Render::coveredCount() const {
  return std::size_t(std::count(covered.begin(), covered.end(), std::uint8_t(1)));
}

namespace {

// A triangle after clipping and projection: screen position (pixels, y down), 1/z, u/z, v/z.
struct Tri {
  float x[3], y[3], iz[3], uz[3], vz[3];
  std::uint32_t tex;
  int x0, x1, y0, y1;  // pixel bounds, inclusive, clamped to the image
};

struct ViewVertex {
  double x, y, z, u, v;
};

struct Frame {
  std::array<double, 3> eye, r, u, f;  // eye relative to the scene origin; right, up, forward
  double focal;                       // pixels per unit of x/z
  double tanX, tanY;                  // half-extent of the frustum at z = 1
  double cx, cy;
  int width, height;
  double nearPlane;
};

Frame makeFrame(const Scene& scene, const Camera& cam) {
  Frame fr{};
  for (std::size_t k = 0; k < 3; ++k) fr.eye[k] = cam.eye[k] - scene.origin[k];
  std::array<double, 3> f{cam.target[0] - cam.eye[0], cam.target[1] - cam.eye[1], cam.target[2] - cam.eye[2]};
  const auto norm = [](std::array<double, 3> v) {
    const double l = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    return l > 0 ? std::array<double, 3>{v[0] / l, v[1] / l, v[2] / l} : v;
  };
  const auto cross = [](const std::array<double, 3>& a, const std::array<double, 3>& b) {
    return std::array<double, 3>{a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
  };
  f = norm(f);
  std::array<double, 3> r = cross(f, cam.up);
  if (std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) < 1e-9) r = cross(f, {0, 1, 0});  // up along the view
  r = norm(r);
  fr.f = f;
  fr.r = r;
  fr.u = cross(r, f);
  fr.width = cam.width;
  fr.height = cam.height;
  fr.tanY = std::tan(cam.fovYRadians / 2);
  fr.focal = (cam.height / 2.0) / fr.tanY;
  fr.tanX = (cam.width / 2.0) / fr.focal;
  fr.cx = cam.width / 2.0;
  fr.cy = cam.height / 2.0;
  fr.nearPlane = cam.nearPlane;
  return fr;
}

// Bit mask of the frustum planes (left, right, bottom, top, near) a view-space point is outside of.
unsigned outcode(const Frame& fr, double x, double y, double z) {
  unsigned c = 0;
  if (x < -z * fr.tanX) c |= 1;
  if (x > z * fr.tanX) c |= 2;
  if (y < -z * fr.tanY) c |= 4;
  if (y > z * fr.tanY) c |= 8;
  if (z < fr.nearPlane) c |= 16;
  return c;
}

void emit(const Frame& fr, const ViewVertex* v, std::uint32_t tex, std::vector<Tri>& out) {
  Tri t{};
  double minX = 1e30, maxX = -1e30, minY = 1e30, maxY = -1e30;
  for (int k = 0; k < 3; ++k) {
    const double iz = 1.0 / v[k].z;
    const double sx = fr.cx + v[k].x * iz * fr.focal, sy = fr.cy - v[k].y * iz * fr.focal;
    t.x[k] = float(sx);
    t.y[k] = float(sy);
    t.iz[k] = float(iz);
    t.uz[k] = float(v[k].u * iz);
    t.vz[k] = float(v[k].v * iz);
    minX = std::min(minX, sx);
    maxX = std::max(maxX, sx);
    minY = std::min(minY, sy);
    maxY = std::max(maxY, sy);
  }
  // Pixel centres x + 0.5 inside [minX, maxX].
  const double px0 = std::ceil(minX - 0.5), px1 = std::floor(maxX - 0.5);
  const double py0 = std::ceil(minY - 0.5), py1 = std::floor(maxY - 0.5);
  if (px1 < 0 || py1 < 0 || px0 > fr.width - 1 || py0 > fr.height - 1 || px0 > px1 || py0 > py1) return;
  t.x0 = int(std::max(0.0, px0));
  t.x1 = int(std::min(double(fr.width - 1), px1));
  t.y0 = int(std::max(0.0, py0));
  t.y1 = int(std::min(double(fr.height - 1), py1));
  t.tex = tex;
  out.push_back(t);
}

// Clips a view-space triangle against the near plane and emits 0, 1 or 2 triangles.
void clipAndEmit(const Frame& fr, const ViewVertex (&in)[3], std::uint32_t tex, std::vector<Tri>& out) {
  ViewVertex poly[4];
  int n = 0;
  for (int k = 0; k < 3; ++k) {
    const ViewVertex& a = in[k];
    const ViewVertex& b = in[(k + 1) % 3];
    const bool ain = a.z >= fr.nearPlane, bin = b.z >= fr.nearPlane;
    if (ain) poly[n++] = a;
    if (ain != bin) {
      const double s = (fr.nearPlane - a.z) / (b.z - a.z);
      poly[n++] = {a.x + s * (b.x - a.x), a.y + s * (b.y - a.y), fr.nearPlane, a.u + s * (b.u - a.u),
                   a.v + s * (b.v - a.v)};
    }
  }
  if (n < 3) return;
  ViewVertex t0[3] = {poly[0], poly[1], poly[2]};
  emit(fr, t0, tex, out);
  if (n == 4) {
    ViewVertex t1[3] = {poly[0], poly[2], poly[3]};
    emit(fr, t1, tex, out);
  }
}

void setupChunk(const Frame& fr, const SceneChunk& c, std::vector<Tri>& out) {
  // Whole-chunk cull on the corners of its box.
  unsigned all = 31;
  for (int i = 0; i < 8; ++i) {
    const double p[3] = {(i & 1) ? c.bmax[0] : c.bmin[0], (i & 2) ? c.bmax[1] : c.bmin[1], (i & 4) ? c.bmax[2] : c.bmin[2]};
    const double d[3] = {p[0] - fr.eye[0], p[1] - fr.eye[1], p[2] - fr.eye[2]};
    const double x = d[0] * fr.r[0] + d[1] * fr.r[1] + d[2] * fr.r[2];
    const double y = d[0] * fr.u[0] + d[1] * fr.u[1] + d[2] * fr.u[2];
    const double z = d[0] * fr.f[0] + d[1] * fr.f[1] + d[2] * fr.f[2];
    all &= outcode(fr, x, y, z);
  }
  if (all) return;
  const std::size_t nv = c.positions.size() / 3;
  std::vector<ViewVertex> vv(nv);
  std::vector<unsigned> codes(nv);
  const bool uv = !c.uvs.empty();
  for (std::size_t i = 0; i < nv; ++i) {
    const double d[3] = {c.positions[3 * i] - fr.eye[0], c.positions[3 * i + 1] - fr.eye[1], c.positions[3 * i + 2] - fr.eye[2]};
    ViewVertex& v = vv[i];
    v.x = d[0] * fr.r[0] + d[1] * fr.r[1] + d[2] * fr.r[2];
    v.y = d[0] * fr.u[0] + d[1] * fr.u[1] + d[2] * fr.u[2];
    v.z = d[0] * fr.f[0] + d[1] * fr.f[1] + d[2] * fr.f[2];
    v.u = uv ? c.uvs[2 * i] : 0.0;
    v.v = uv ? c.uvs[2 * i + 1] : 0.0;
    codes[i] = outcode(fr, v.x, v.y, v.z);
  }
  const std::size_t nt = c.indices.size() / 3;
  for (std::size_t t = 0; t < nt; ++t) {
    const std::uint32_t a = c.indices[3 * t], b = c.indices[3 * t + 1], d = c.indices[3 * t + 2];
    if (a >= nv || b >= nv || d >= nv) continue;
    if (codes[a] & codes[b] & codes[d]) continue;
    const ViewVertex in[3] = {vv[a], vv[b], vv[d]};
    const std::uint32_t tex = t < c.faceTexture.size() ? c.faceTexture[t] : kNoTexture;
    if ((codes[a] | codes[b] | codes[d]) & 16)
      clipAndEmit(fr, in, tex, out);
    else
      emit(fr, in, tex, out);
  }
}

inline double edge(double ax, double ay, double bx, double by, double px, double py) {
  return (bx - ax) * (py - ay) - (by - ay) * (px - ax);
}

// Barycentric weights of (px, py) in t (may be outside: the plane is extrapolated).
inline void bary(const Tri& t, double px, double py, double area, double w[3]) {
  w[0] = edge(t.x[1], t.y[1], t.x[2], t.y[2], px, py) / area;
  w[1] = edge(t.x[2], t.y[2], t.x[0], t.y[0], px, py) / area;
  w[2] = 1.0 - w[0] - w[1];
}

inline void uvAt(const Tri& t, double px, double py, double area, double& u, double& v) {
  double w[3];
  bary(t, px, py, area, w);
  const double iz = w[0] * t.iz[0] + w[1] * t.iz[1] + w[2] * t.iz[2];
  const double uz = w[0] * t.uz[0] + w[1] * t.uz[1] + w[2] * t.uz[2];
  const double vz = w[0] * t.vz[0] + w[1] * t.vz[1] + w[2] * t.vz[2];
  u = iz != 0 ? uz / iz : 0;
  v = iz != 0 ? vz / iz : 0;
}

// Bilinear sample of one mip level, clamp to edge; adds weight * RGB to acc.
inline void bilinear(const MipTexture& m, std::size_t level, double u, double v, double weight, double acc[3]) {
  const int w = m.width[level], h = m.height[level];
  const std::uint8_t* p = m.levels[level].data();
  const double x = std::clamp(u * w - 0.5, 0.0, double(w - 1)), y = std::clamp(v * h - 0.5, 0.0, double(h - 1));
  const int x0 = int(x), y0 = int(y);
  const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
  const double fx = x - x0, fy = y - y0;
  const auto at = [&](int xx, int yy, int c) { return double(p[(std::size_t(yy) * std::size_t(w) + std::size_t(xx)) * 4 + std::size_t(c)]); };
  for (int c = 0; c < 3; ++c) {
    const double top = at(x0, y0, c) * (1 - fx) + at(x1, y0, c) * fx;
    const double bot = at(x0, y1, c) * (1 - fx) + at(x1, y1, c) * fx;
    acc[c] += weight * (top * (1 - fy) + bot * fy);
  }
}

}  // namespace

Render render(const Scene& scene, const Camera& camera, const std::vector<std::uint8_t>* chunkMask) {
  const Frame fr = makeFrame(scene, camera);
  Render out;
  out.width = camera.width;
  out.height = camera.height;
  const std::size_t npx = std::size_t(camera.width) * std::size_t(camera.height);
  out.rgb.assign(npx * 3, 0);
  out.covered.assign(npx, 0);
  if (camera.width <= 0 || camera.height <= 0) return out;

  // Setup, per chunk in parallel, concatenated in chunk order (deterministic).
  std::vector<std::vector<Tri>> perChunk(scene.chunks.size());
  tbb::parallel_for(std::size_t(0), scene.chunks.size(), [&](std::size_t i) {
    if (chunkMask && (i >= chunkMask->size() || !(*chunkMask)[i])) return;
    setupChunk(fr, scene.chunks[i], perChunk[i]);
  });
  std::vector<Tri> tris;
  {
    std::size_t n = 0;
    for (const auto& v : perChunk) n += v.size();
    tris.reserve(n);
    for (auto& v : perChunk) {
      tris.insert(tris.end(), v.begin(), v.end());
      std::vector<Tri>().swap(v);
    }
  }

  // Bin by bands of rows.
  constexpr int kBand = 8;
  const int bands = (camera.height + kBand - 1) / kBand;
  std::vector<std::vector<std::uint32_t>> bins(static_cast<std::size_t>(bands));
  for (std::size_t i = 0; i < tris.size(); ++i)
    for (int b = tris[i].y0 / kBand; b <= tris[i].y1 / kBand; ++b) bins[std::size_t(b)].push_back(std::uint32_t(i));

  // Visibility: nearest triangle per pixel (largest 1/z), first in scene order on ties.
  constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
  std::vector<float> depth(npx, 0.0f);
  std::vector<std::uint32_t> id(npx, kNone);
  tbb::parallel_for(0, bands, [&](int b) {
    const int r0 = b * kBand, r1 = std::min(camera.height - 1, r0 + kBand - 1);
    for (const std::uint32_t ti : bins[std::size_t(b)]) {
      const Tri& t = tris[ti];
      const double area = edge(t.x[0], t.y[0], t.x[1], t.y[1], t.x[2], t.y[2]);
      if (area == 0 || !std::isfinite(area)) continue;
      const int y0 = std::max(r0, t.y0), y1 = std::min(r1, t.y1);
      for (int y = y0; y <= y1; ++y) {
        const double py = y + 0.5;
        for (int x = t.x0; x <= t.x1; ++x) {
          const double px = x + 0.5;
          const double e0 = edge(t.x[1], t.y[1], t.x[2], t.y[2], px, py);
          const double e1 = edge(t.x[2], t.y[2], t.x[0], t.y[0], px, py);
          const double e2 = edge(t.x[0], t.y[0], t.x[1], t.y[1], px, py);
          const bool inside = area > 0 ? (e0 >= 0 && e1 >= 0 && e2 >= 0) : (e0 <= 0 && e1 <= 0 && e2 <= 0);
          if (!inside) continue;
          const double iz = (e0 * t.iz[0] + e1 * t.iz[1] + e2 * t.iz[2]) / area;
          const std::size_t p = std::size_t(y) * std::size_t(camera.width) + std::size_t(x);
          if (float(iz) > depth[p]) {
            depth[p] = float(iz);
            id[p] = ti;
          }
        }
      }
    }
  });

  // Shading.
  tbb::parallel_for(0, camera.height, [&](int y) {
    for (int x = 0; x < camera.width; ++x) {
      const std::size_t p = std::size_t(y) * std::size_t(camera.width) + std::size_t(x);
      if (id[p] == kNone) continue;
      const Tri& t = tris[id[p]];
      out.covered[p] = 1;
      std::uint8_t* o = &out.rgb[3 * p];
      if (t.tex == kNoTexture) {
        o[0] = o[1] = o[2] = kUntexturedGrey;
        continue;
      }
      const MipTexture& m = scene.textures[t.tex];
      const double area = edge(t.x[0], t.y[0], t.x[1], t.y[1], t.x[2], t.y[2]);
      const double px = x + 0.5, py = y + 0.5;
      double u, v, ux, vx, uy, vy;
      uvAt(t, px, py, area, u, v);
      uvAt(t, px + 1, py, area, ux, vx);
      uvAt(t, px, py + 1, area, uy, vy);
      const double w0 = m.width[0], h0 = m.height[0];
      const double dx = std::hypot((ux - u) * w0, (vx - v) * h0), dy = std::hypot((uy - u) * w0, (vy - v) * h0);
      const double rho = std::max(dx, dy);
      const double maxLevel = double(m.levels.size() - 1);
      const double lambda = rho > 1 && std::isfinite(rho) ? std::min(std::log2(rho), maxLevel) : 0.0;
      const std::size_t l0 = std::size_t(lambda);
      const double fl = lambda - double(l0);
      double acc[3] = {0, 0, 0};
      bilinear(m, l0, u, v, 1 - fl, acc);
      if (fl > 0 && l0 + 1 < m.levels.size()) bilinear(m, l0 + 1, u, v, fl, acc);
      for (int c = 0; c < 3; ++c) o[c] = std::uint8_t(std::clamp(std::lround(acc[c]), 0L, 255L));
    }
  });
  return out;
}

Render renderSupersampled(const Scene& scene, const Camera& camera, int n, const std::vector<std::uint8_t>* chunkMask) {
  if (n <= 1) return render(scene, camera, chunkMask);
  Camera big = camera;
  big.width = camera.width * n;
  big.height = camera.height * n;
  const Render hi = render(scene, big, chunkMask);
  Render out;
  out.width = camera.width;
  out.height = camera.height;
  const std::size_t np = std::size_t(out.width) * std::size_t(out.height);
  out.rgb.assign(3 * np, 0);
  out.covered.assign(np, 0);
  tbb::parallel_for(0, out.height, [&](int y) {
    for (int x = 0; x < out.width; ++x) {
      int count = 0;
      unsigned sum[3] = {0, 0, 0};
      for (int sy = 0; sy < n; ++sy)
        for (int sx = 0; sx < n; ++sx) {
          const std::size_t q = std::size_t(y * n + sy) * std::size_t(big.width) + std::size_t(x * n + sx);
          if (!hi.covered[q]) continue;
          ++count;
          for (int c = 0; c < 3; ++c) sum[c] += hi.rgb[3 * q + std::size_t(c)];
        }
      if (2 * count <= n * n) continue;
      const std::size_t p = std::size_t(y) * std::size_t(out.width) + std::size_t(x);
      out.covered[p] = 1;
      for (int c = 0; c < 3; ++c) out.rgb[3 * p + std::size_t(c)] = std::uint8_t((sum[c] + unsigned(count) / 2) / unsigned(count));
    }
  });
  return out;
}

}  // namespace citylod::compare

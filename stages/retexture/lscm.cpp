// LSCM (Lévy et al. 2002). For a triangle with local orthonormal coordinates (x_j, y_j) and
// W_j = (x_{j+2} - x_{j+1}) + i (y_{j+2} - y_{j+1}), the conformality condition is
// sum_j W_j (u_j + i v_j) = 0, weighted by 1/sqrt(2 area). Two pinned vertices remove the
// similarity freedom; the rest is a linear least-squares problem.
#include "stages/retexture/lscm.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

namespace citylod::retex {

namespace {

struct Local {
  double x[3], y[3];
  double area;
};

Local localFrame(const std::array<double, 3>& p0, const std::array<double, 3>& p1, const std::array<double, 3>& p2) {
  Local L{};
  const double e1[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
  const double e2[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]};
  const double l1 = std::sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
  const double n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
  const double ln = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  L.area = 0.5 * ln;
  if (!(l1 > 0) || !(ln > 0)) {
    L.area = 0;
    return L;
  }
  const double ax[3] = {e1[0] / l1, e1[1] / l1, e1[2] / l1};
  const double nn[3] = {n[0] / ln, n[1] / ln, n[2] / ln};
  const double ay[3] = {nn[1] * ax[2] - nn[2] * ax[1], nn[2] * ax[0] - nn[0] * ax[2], nn[0] * ax[1] - nn[1] * ax[0]};
  L.x[0] = 0;
  L.y[0] = 0;
  L.x[1] = l1;
  L.y[1] = 0;
  L.x[2] = e2[0] * ax[0] + e2[1] * ax[1] + e2[2] * ax[2];
  L.y[2] = e2[0] * ay[0] + e2[1] * ay[1] + e2[2] * ay[2];
  return L;
}

double uvArea(const std::array<double, 2>& a, const std::array<double, 2>& b, const std::array<double, 2>& c) {
  return 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]));
}

/// max(sigma_max, 1 / sigma_min) of the affine map from a triangle's local frame (x, y; corner 0
/// at the origin, corner 1 on the x axis) to its UV corners; +inf when flipped or degenerate.
double triangleStretch(const double* x, const double* y, const std::array<double, 2>& a, const std::array<double, 2>& b,
                       const std::array<double, 2>& c) {
  if (!(uvArea(a, b, c) > 0)) return std::numeric_limits<double>::infinity();
  const double m00 = x[1], m01 = x[2], m10 = y[1], m11 = y[2];
  const double det = m00 * m11 - m01 * m10;
  if (!(std::abs(det) > 0)) return std::numeric_limits<double>::infinity();
  const double i00 = m11 / det, i01 = -m01 / det, i10 = -m10 / det, i11 = m00 / det;
  const double d00 = b[0] - a[0], d01 = c[0] - a[0], d10 = b[1] - a[1], d11 = c[1] - a[1];
  const double j00 = d00 * i00 + d01 * i10, j01 = d00 * i01 + d01 * i11;
  const double j10 = d10 * i00 + d11 * i10, j11 = d10 * i01 + d11 * i11;
  const double e = (j00 + j11) / 2, f = (j00 - j11) / 2, g = (j10 + j01) / 2, h = (j10 - j01) / 2;
  const double qq = std::sqrt(e * e + h * h), r = std::sqrt(f * f + g * g);
  const double s1 = qq + r, s2 = std::abs(qq - r);
  return s2 > 1e-12 ? std::max(s1, 1 / s2) : std::numeric_limits<double>::infinity();
}

/// UV area = surface area (area3), mirrored when most of the UV area is negative; false when
/// the map has no area.
bool normalizeArea(const std::vector<std::array<std::uint32_t, 3>>& triangles, double area3,
                   std::vector<std::array<double, 2>>& uv) {
  double signedArea = 0;
  for (const auto& t : triangles) signedArea += uvArea(uv[t[0]], uv[t[1]], uv[t[2]]);
  if (signedArea < 0) {
    for (auto& p : uv) p[1] = -p[1];
    signedArea = -signedArea;
  }
  if (!(signedArea > 0) || !std::isfinite(signedArea)) return false;
  const double s = std::sqrt(area3 / signedArea);
  for (auto& p : uv) p = {p[0] * s, p[1] * s};
  return true;
}

}  // namespace

bool lscm(const std::vector<std::array<double, 3>>& positions, const std::vector<std::array<std::uint32_t, 3>>& triangles,
          std::vector<std::array<double, 2>>& uv) {
  const std::size_t n = positions.size();
  uv.assign(n, {0, 0});
  if (n < 3 || triangles.empty()) return false;
  if (triangles.size() == 1) {  // a single triangle: its own local frame is exact
    const auto& t = triangles[0];
    const Local L = localFrame(positions[t[0]], positions[t[1]], positions[t[2]]);
    if (!(L.area > 0)) return false;
    for (int j = 0; j < 3; ++j) uv[t[std::size_t(j)]] = {L.x[j], L.y[j]};
    return true;
  }
  // Pins: extreme vertices along the longest axis of the chart's box.
  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  for (const auto& p : positions)
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], p[std::size_t(k)]);
      hi[k] = std::max(hi[k], p[std::size_t(k)]);
    }
  int axis = 0;
  for (int k = 1; k < 3; ++k)
    if (hi[k] - lo[k] > hi[axis] - lo[axis]) axis = k;
  std::size_t pinA = 0, pinB = 0;
  for (std::size_t v = 1; v < n; ++v) {
    if (positions[v][std::size_t(axis)] < positions[pinA][std::size_t(axis)]) pinA = v;
    if (positions[v][std::size_t(axis)] > positions[pinB][std::size_t(axis)]) pinB = v;
  }
  if (pinA == pinB) return false;
  double dAB = 0;
  for (int k = 0; k < 3; ++k) dAB += (positions[pinB][std::size_t(k)] - positions[pinA][std::size_t(k)]) * (positions[pinB][std::size_t(k)] - positions[pinA][std::size_t(k)]);
  dAB = std::sqrt(dAB);
  std::vector<int> col(n, -1);
  int nFree = 0;
  for (std::size_t v = 0; v < n; ++v)
    if (v != pinA && v != pinB) col[v] = nFree++;
  const double pinU[2] = {0, dAB};  // pinA -> (0,0), pinB -> (dAB, 0)

  // The normal equations A^T A x = A^T b assembled directly, triangle by triangle (each gives a
  // real and an imaginary row over its free corners' u and v): only the lower triangle, which
  // is all the LDLT reads.
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(triangles.size() * 21);
  Eigen::VectorXd Atb = Eigen::VectorXd::Zero(2 * nFree);
  int rows = 0;
  double area3 = 0;
  for (const auto& t : triangles) {
    const Local L = localFrame(positions[t[0]], positions[t[1]], positions[t[2]]);
    if (!(L.area > 0)) continue;
    area3 += L.area;
    const double w = 1.0 / std::sqrt(2 * L.area);
    double br = 0, bi = 0;
    int col6[6];
    double re6[6], im6[6];  // the column's coefficient in the real and in the imaginary row
    int m = 0;
    for (int j = 0; j < 3; ++j) {
      const int j1 = (j + 1) % 3, j2 = (j + 2) % 3;
      const double wr = (L.x[j2] - L.x[j1]) * w, wi = (L.y[j2] - L.y[j1]) * w;
      const std::size_t v = t[std::size_t(j)];
      if (col[v] >= 0) {
        // real: wr*u - wi*v ; imag: wi*u + wr*v
        col6[m] = 2 * col[v];
        re6[m] = wr;
        im6[m++] = wi;
        col6[m] = 2 * col[v] + 1;
        re6[m] = -wi;
        im6[m++] = wr;
      } else {
        const double pu = v == pinA ? pinU[0] : pinU[1];  // pinned v = 0
        br -= wr * pu;
        bi -= wi * pu;
      }
    }
    for (int a = 0; a < m; ++a) {
      Atb[col6[a]] += re6[a] * br + im6[a] * bi;
      for (int b = 0; b < m; ++b)
        if (col6[a] >= col6[b]) trip.emplace_back(col6[a], col6[b], re6[a] * re6[b] + im6[a] * im6[b]);
    }
    rows += 2;
  }
  if (rows == 0 || !(area3 > 0)) return false;
  Eigen::SparseMatrix<double> AtA(2 * nFree, 2 * nFree);
  AtA.setFromTriplets(trip.begin(), trip.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(AtA);
  if (solver.info() != Eigen::Success) return false;
  const Eigen::VectorXd x = solver.solve(Atb);
  if (solver.info() != Eigen::Success) return false;
  for (std::size_t v = 0; v < n; ++v) {
    if (col[v] >= 0) {
      uv[v] = {x[2 * col[v]], x[2 * col[v] + 1]};
    } else {
      uv[v] = {v == pinA ? pinU[0] : pinU[1], 0};
    }
    if (!std::isfinite(uv[v][0]) || !std::isfinite(uv[v][1])) return false;
  }
  // Orientation: mirror when most area is negative; then scale to preserve area.
  return normalizeArea(triangles, area3, uv);
}


bool normalizeMap(const std::vector<std::array<double, 3>>& positions,
                  const std::vector<std::array<std::uint32_t, 3>>& triangles, std::vector<std::array<double, 2>>& uv) {
  double area3 = 0;
  for (const auto& t : triangles) {
    const double a = localFrame(positions[t[0]], positions[t[1]], positions[t[2]]).area;
    if (a > 0) area3 += a;
  }
  return area3 > 0 && normalizeArea(triangles, area3, uv);
}

bool arap(const std::vector<std::array<double, 3>>& positions, const std::vector<std::array<std::uint32_t, 3>>& triangles,
          std::vector<std::array<double, 2>>& uv, int iterations, double bound, int passes) {
  const std::size_t n = positions.size();
  if (n < 3 || triangles.size() < 2 || uv.size() != n || iterations <= 0) return false;
  struct Tri {
    std::array<std::uint32_t, 3> v;
    double x[3], y[3];   // local isometric frame
    double w[3];         // weight of edge (j+1, j+2): cot of the angle at j, halved
    double area;
    double k;            // per-triangle factor of its edge weights
  };
  std::vector<Tri> ts;
  ts.reserve(triangles.size());
  double area3 = 0;
  for (const auto& t : triangles) {
    const Local L = localFrame(positions[t[0]], positions[t[1]], positions[t[2]]);
    if (!(L.area > 1e-12)) continue;
    area3 += L.area;
    Tri T{};
    T.v = t;
    T.area = L.area;
    for (int j = 0; j < 3; ++j) {
      T.x[j] = L.x[j];
      T.y[j] = L.y[j];
    }
    for (int j = 0; j < 3; ++j) {
      const int a = (j + 1) % 3, b = (j + 2) % 3;
      const double ux = L.x[a] - L.x[j], uy = L.y[a] - L.y[j], vx = L.x[b] - L.x[j], vy = L.y[b] - L.y[j];
      const double c = ux * vx + uy * vy, sn = std::abs(ux * vy - uy * vx);
      const double cot = sn > 0 ? c / sn : 0;
      T.w[j] = 0.5 * std::clamp(cot, 1e-3, 1e3);
    }
    ts.push_back(T);
  }
  if (ts.size() < 2 || !(area3 > 0)) return false;
  // Every triangle counts about alike (the stretch bound is per triangle, whatever its area):
  // the cotangent energy is area-weighted, so a sliver's distortion would cost it nothing.
  const double meanArea = area3 / double(ts.size());
  for (Tri& T : ts) T.k = std::clamp(meanArea / T.area, 1.0, 1e3);
  std::vector<std::array<double, 2>> cur = uv;
  // Start from the input map scaled to the surface's area (ARAP is not scale-free).
  if (!normalizeArea(triangles, area3, cur)) return false;
  std::vector<std::array<double, 2>> best;
  double bestStretch = std::numeric_limits<double>::infinity();
  const int N = int(n);
  Eigen::VectorXd bu(N), bv(N), xu(N), xv(N);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
  // The matrix's pattern is the same every pass: built (and its fill-reducing ordering analysed)
  // once; later passes add the entries, in the same order, into the slots the first found.
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(ts.size() * 12 + n + 1);
  std::vector<int> slot;
  Eigen::SparseMatrix<double> Lm(N, N);
  for (int pass = 0; pass < std::max(1, passes); ++pass) {
    trip.clear();
    double wsum = 0;
    for (const Tri& T : ts)
      for (int j = 0; j < 3; ++j) {
        const std::uint32_t a = T.v[std::size_t((j + 1) % 3)], b = T.v[std::size_t((j + 2) % 3)];
        const double w = T.k * T.w[j];
        wsum += w;
        trip.emplace_back(int(a), int(a), w);
        trip.emplace_back(int(b), int(b), w);
        trip.emplace_back(int(a), int(b), -w);
        trip.emplace_back(int(b), int(a), -w);
      }
    // Translation is free: a soft pin of vertex 0 where it is (the optimum keeps it there).
    const double pin = wsum / double(3 * ts.size());
    trip.emplace_back(0, 0, pin);
    const double eps = 1e-9 * pin;  // keeps a vertex of degenerate triangles only where it is
    for (std::size_t k = 0; k < n; ++k) trip.emplace_back(int(k), int(k), eps);
    if (pass == 0) {
      Lm.setFromTriplets(trip.begin(), trip.end());
      solver.analyzePattern(Lm);
      const int* outer = Lm.outerIndexPtr();
      const int* inner = Lm.innerIndexPtr();
      slot.resize(trip.size());
      for (std::size_t t = 0; t < trip.size(); ++t)
        slot[t] = int(std::lower_bound(inner + outer[trip[t].col()], inner + outer[trip[t].col() + 1], trip[t].row()) - inner);
    } else {  // setFromTriplets' sums: each slot's entries added in the triplets' order
      double* val = Lm.valuePtr();
      std::fill(val, val + Lm.nonZeros(), 0.0);
      for (std::size_t t = 0; t < trip.size(); ++t) val[slot[t]] += trip[t].value();
    }
    solver.factorize(Lm);
    if (solver.info() != Eigen::Success) break;
    bool failed = false;
    for (int it = 0; it < iterations && !failed; ++it) {
      const std::array<double, 2> anchor = cur[0];
      bu.setZero();
      bv.setZero();
      bu[0] += pin * anchor[0];
      bv[0] += pin * anchor[1];
      for (std::size_t k = 0; k < n; ++k) {
        bu[int(k)] += eps * cur[k][0];
        bv[int(k)] += eps * cur[k][1];
      }
      for (const Tri& T : ts) {
        // Local step: the rotation closest to the triangle's map (2x2: from its similarity part).
        double m00 = 0, m01 = 0, m10 = 0, m11 = 0;
        for (int j = 0; j < 3; ++j) {
          const std::uint32_t a = T.v[std::size_t((j + 1) % 3)], b = T.v[std::size_t((j + 2) % 3)];
          const int ja = (j + 1) % 3, jb = (j + 2) % 3;
          const double du = cur[a][0] - cur[b][0], dv = cur[a][1] - cur[b][1];
          const double dx = T.x[ja] - T.x[jb], dy = T.y[ja] - T.y[jb];
          m00 += T.w[j] * du * dx;
          m01 += T.w[j] * du * dy;
          m10 += T.w[j] * dv * dx;
          m11 += T.w[j] * dv * dy;
        }
        // The closest rotation: angle of (m00 + m11, m10 - m01); cos and sin by normalizing.
        const double rc = m00 + m11, rs = m10 - m01, rl = std::sqrt(rc * rc + rs * rs);  // not hypot: 3% of the lod stage
        const double c = rl > 0 ? rc / rl : 1, sn = rl > 0 ? rs / rl : 0;
        for (int j = 0; j < 3; ++j) {
          const std::uint32_t a = T.v[std::size_t((j + 1) % 3)], b = T.v[std::size_t((j + 2) % 3)];
          const int ja = (j + 1) % 3, jb = (j + 2) % 3;
          const double dx = T.x[ja] - T.x[jb], dy = T.y[ja] - T.y[jb];
          const double w = T.k * T.w[j];
          const double rx = c * dx - sn * dy, ry = sn * dx + c * dy;
          bu[int(a)] += w * rx;
          bv[int(a)] += w * ry;
          bu[int(b)] -= w * rx;
          bv[int(b)] -= w * ry;
        }
      }
      xu = solver.solve(bu);
      xv = solver.solve(bv);
      if (solver.info() != Eigen::Success) failed = true;
      for (std::size_t k = 0; k < n && !failed; ++k) {
        if (!std::isfinite(xu[int(k)]) || !std::isfinite(xv[int(k)])) failed = true;
        cur[k] = {xu[int(k)], xv[int(k)]};
      }
    }
    if (failed) break;
    std::vector<std::array<double, 2>> out = cur;
    if (!normalizeArea(triangles, area3, out)) break;
    // The worst triangle of this pass; the best pass is kept.
    double worst = 1;
    std::vector<double> st(ts.size());
    for (std::size_t t = 0; t < ts.size(); ++t) {
      const Tri& T = ts[t];
      st[t] = triangleStretch(T.x, T.y, out[T.v[0]], out[T.v[1]], out[T.v[2]]);
      worst = std::max(worst, st[t]);
    }
    if (worst < bestStretch) {
      bestStretch = worst;
      best = out;
    }
    if (!(bound > 0) || worst <= bound) break;
    // Still folded after three passes: reweighting rarely unfolds it later (production5: 96 of
    // ~22k maps that passed came after that, for a fifth of all passes).
    if (pass >= 2 && !std::isfinite(worst)) break;
    // Reweighted (towards the max): triangles near or over the bound weigh more next pass.
    const double knee = 0.75 * bound;
    for (std::size_t t = 0; t < ts.size(); ++t)
      if (st[t] > knee) ts[t].k *= std::isfinite(st[t]) ? std::min(100.0, (st[t] / knee) * (st[t] / knee)) : 100.0;
    cur = out;
  }
  if (best.empty()) return false;
  uv = std::move(best);
  return true;
}

ParamQuality paramQuality(const std::vector<std::array<double, 3>>& positions,
                          const std::vector<std::array<std::uint32_t, 3>>& triangles,
                          const std::vector<std::array<double, 2>>& uv, double bound) {
  ParamQuality q;
  for (std::size_t ti = 0; ti < triangles.size(); ++ti) {
    const auto& t = triangles[ti];
    const Local L = localFrame(positions[t[0]], positions[t[1]], positions[t[2]]);
    if (!(L.area > 1e-12)) continue;
    const auto &a = uv[t[0]], &b = uv[t[1]], &c = uv[t[2]];
    const double ua = uvArea(a, b, c);
    if (!(ua > 0)) {
      ++q.flipped;
      if (bound > 0) q.bad.push_back(std::uint32_t(ti));
      continue;
    }
    // Not flipped, not degenerate (area > 1e-12): infinite only where it collapses to a line.
    const double st = triangleStretch(L.x, L.y, a, b, c);
    const double stretch = std::isfinite(st) ? st : 1e12;
    q.maxStretch = std::max(q.maxStretch, stretch);
    if (bound > 0 && !(stretch <= bound)) q.bad.push_back(std::uint32_t(ti));
  }
  return q;
}

}  // namespace citylod::retex

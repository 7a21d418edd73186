// LSCM (Lévy et al. 2002). For a triangle with local orthonormal coordinates (x_j, y_j) and
// W_j = (x_{j+2} - x_{j+1}) + i (y_{j+2} - y_{j+1}), the conformality condition is
// sum_j W_j (u_j + i v_j) = 0, weighted by 1/sqrt(2 area). Two pinned vertices remove the
// similarity freedom; the rest is a linear least-squares problem.
#include "stages/retexture/lscm.h"

#include <algorithm>
#include <cmath>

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

  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(triangles.size() * 12);
  std::vector<double> rhs;
  rhs.reserve(triangles.size() * 2);
  int row = 0;
  double area3 = 0;
  for (const auto& t : triangles) {
    const Local L = localFrame(positions[t[0]], positions[t[1]], positions[t[2]]);
    if (!(L.area > 0)) continue;
    area3 += L.area;
    const double w = 1.0 / std::sqrt(2 * L.area);
    double br = 0, bi = 0;
    for (int j = 0; j < 3; ++j) {
      const int j1 = (j + 1) % 3, j2 = (j + 2) % 3;
      const double wr = (L.x[j2] - L.x[j1]) * w, wi = (L.y[j2] - L.y[j1]) * w;
      const std::size_t v = t[std::size_t(j)];
      if (col[v] >= 0) {
        // real: wr*u - wi*v ; imag: wi*u + wr*v
        trip.emplace_back(row, 2 * col[v], wr);
        trip.emplace_back(row, 2 * col[v] + 1, -wi);
        trip.emplace_back(row + 1, 2 * col[v], wi);
        trip.emplace_back(row + 1, 2 * col[v] + 1, wr);
      } else {
        const double pu = v == pinA ? pinU[0] : pinU[1];  // pinned v = 0
        br -= wr * pu;
        bi -= wi * pu;
      }
    }
    rhs.push_back(br);
    rhs.push_back(bi);
    row += 2;
  }
  if (row == 0 || !(area3 > 0)) return false;
  Eigen::SparseMatrix<double> A(row, 2 * nFree);
  A.setFromTriplets(trip.begin(), trip.end());
  const Eigen::Map<const Eigen::VectorXd> b(rhs.data(), row);
  const Eigen::SparseMatrix<double> AtA = A.transpose() * A;
  const Eigen::VectorXd Atb = A.transpose() * b;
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
  double signedArea = 0;
  for (const auto& t : triangles) signedArea += uvArea(uv[t[0]], uv[t[1]], uv[t[2]]);
  if (signedArea < 0) {
    for (auto& p : uv) p[1] = -p[1];
    signedArea = -signedArea;
  }
  if (!(signedArea > 0)) return false;
  const double s = std::sqrt(area3 / signedArea);
  for (auto& p : uv) p = {p[0] * s, p[1] * s};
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
    // J = [b-a, c-a] * inverse([q1-q0, q2-q0]); q0 = 0.
    const double m00 = L.x[1], m01 = L.x[2], m10 = L.y[1], m11 = L.y[2];
    const double det = m00 * m11 - m01 * m10;
    const double i00 = m11 / det, i01 = -m01 / det, i10 = -m10 / det, i11 = m00 / det;
    const double d00 = b[0] - a[0], d01 = c[0] - a[0], d10 = b[1] - a[1], d11 = c[1] - a[1];
    const double j00 = d00 * i00 + d01 * i10, j01 = d00 * i01 + d01 * i11;
    const double j10 = d10 * i00 + d11 * i10, j11 = d10 * i01 + d11 * i11;
    // Singular values of a 2x2 matrix.
    const double e = (j00 + j11) / 2, f = (j00 - j11) / 2, g = (j10 + j01) / 2, h = (j10 - j01) / 2;
    const double qq = std::sqrt(e * e + h * h), r = std::sqrt(f * f + g * g);
    const double s1 = qq + r, s2 = std::abs(qq - r);
    const double stretch = s2 > 1e-12 ? std::max(s1, 1 / s2) : 1e12;
    q.maxStretch = std::max(q.maxStretch, stretch);
    if (bound > 0 && !(stretch <= bound)) q.bad.push_back(std::uint32_t(ti));
  }
  return q;
}

}  // namespace citylod::retex

// The two solves of the colour stage.
//
// 1. Graph solve (low frequency). Per tile i and Lab channel c a gain g and offset o,
//    x' = g (x - p) + p + o (pivot p = 50 for L*, 0 for a*, b*). Over all border sample pairs k
//    between tiles i and j: minimise  sum_borders (1/n_ij) sum_k (x'_ik - x'_jk)^2
//    + gainWeight sum_i (g_i - 1)^2 + offsetWeight sum_i o_i^2. Solved in Lab because the
//    residual is then (close to) the perceptual seam difference we report, and because an offset
//    in L* leaves the L* high-pass detail untouched. The offset regulariser is the anchor: it
//    fixes the common mode of each connected component (mean offset ~ 0).
// 2. Field solve (per tile, Poisson / membrane with screening, as in Pérez et al., "Poisson Image
//    Editing", SIGGRAPH 2003, moved to the mesh surface). Offsets f on welded vertices minimise
//    sum_edges (f_u - f_v)^2 + (1/l^2) sum_v A_v f_v^2 + dataWeight sum_samples (B f - t)^2,
//    t = (mean of both sides after step 1) - this side after step 1. The target only needs the
//    neighbour's border samples and its GainOffset, never its mesh.
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cmath>

#include "stages/colour/colour.h"
#include "stages/colour/internal.h"

namespace citylod::colour {
namespace {
constexpr std::array<double, 3> kPivot{50, 0, 0};
}

Lab GainOffset::apply(const Lab& x) const {
  Lab r{};
  for (std::size_t c = 0; c < 3; ++c) r[c] = float(gain[c] * (x[c] - kPivot[c]) + kPivot[c] + offset[c]);
  return r;
}

bool GainOffset::identity(double eps) const {
  for (std::size_t c = 0; c < 3; ++c)
    if (std::abs(gain[c] - 1) > eps || std::abs(offset[c]) > eps) return false;
  return true;
}

bool TileCorrection::identity() const {
  if (!lowFrequency.identity(1e-4)) return false;
  for (const Splat& sp : splats)
    for (float v : sp.residual)
      if (std::abs(v) > 1e-3f) return false;
  for (const Lab& o : vertexOffset)
    for (float v : o)
      if (std::abs(v) > 1e-3f) return false;
  return true;
}

LinkMoments momentsOf(const BorderLink& link) {
  LinkMoments m;
  m.tileA = link.tileA;
  m.tileB = link.tileB;
  m.count = double(link.samples.samples.size());
  for (const BorderSample& s : link.samples.samples)
    for (std::size_t c = 0; c < 3; ++c) {
      const double xa = double(s.labA[c]) - kPivot[c], xb = double(s.labB[c]) - kPivot[c];
      auto& q = m.sums[c];
      q[0] += xa, q[1] += xb, q[2] += xa * xa, q[3] += xb * xb, q[4] += xa * xb;
    }
  return m;
}

std::vector<GainOffset> solveGraph(std::size_t tileCount, const std::vector<BorderLink>& links,
                                   const GraphOptions& options) {
  std::vector<LinkMoments> m;
  m.reserve(links.size());
  for (const BorderLink& l : links) m.push_back(momentsOf(l));
  return solveGraph(tileCount, m, options);
}

std::vector<GainOffset> solveGraph(std::size_t tileCount, const std::vector<LinkMoments>& links,
                                   const GraphOptions& options) {
  std::vector<GainOffset> result(tileCount);
  if (tileCount == 0) return result;
  const int per = options.solveGains ? 2 : 1;  // unknowns per tile: [gain,] offset
  const Eigen::Index n = Eigen::Index(tileCount) * per;
  for (std::size_t c = 0; c < 3; ++c) {
    std::vector<Eigen::Triplet<double>> trip;
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n);
    auto gIdx = [&](std::uint32_t t) { return Eigen::Index(t) * per; };
    auto oIdx = [&](std::uint32_t t) { return Eigen::Index(t) * per + per - 1; };
    for (std::uint32_t t = 0; t < tileCount; ++t) {
      if (options.solveGains) trip.emplace_back(gIdx(t), gIdx(t), options.gainWeight);
      trip.emplace_back(oIdx(t), oIdx(t), options.offsetWeight);
      // Unknown gain is g = 1 + dg; we solve for dg so the regulariser's rhs is 0.
    }
    for (const LinkMoments& l : links) {
      if (l.count < double(options.minSamples) || l.tileA == l.tileB || l.tileA >= tileCount || l.tileB >= tileCount)
        continue;
      // Per sample the residual is dgA XA + oA - dgB XB - oB + (XA - XB), X = x - pivot; each
      // border weighs 1 in total (w = 1/count). Its normal equations from the moments:
      const double w = 1.0 / l.count;
      const auto& q = l.sums[c];
      const double sA = q[0], sB = q[1], sAA = q[2], sBB = q[3], sAB = q[4], cnt = l.count;
      std::array<Eigen::Index, 4> idx{};
      std::array<int, 4> kind{};  // 0 gA, 1 oA, 2 gB, 3 oB
      int m = 0;
      if (options.solveGains) idx[std::size_t(m)] = gIdx(l.tileA), kind[std::size_t(m++)] = 0;
      idx[std::size_t(m)] = oIdx(l.tileA), kind[std::size_t(m++)] = 1;
      if (options.solveGains) idx[std::size_t(m)] = gIdx(l.tileB), kind[std::size_t(m++)] = 2;
      idx[std::size_t(m)] = oIdx(l.tileB), kind[std::size_t(m++)] = 3;
      // sum over samples of coef_i * coef_j, coefs (XA, 1, -XB, -1).
      const double M[4][4] = {{sAA, sA, -sAB, -sA}, {sA, cnt, -sB, -cnt}, {-sAB, -sB, sBB, sB}, {-sA, -cnt, sB, cnt}};
      // sum over samples of coef_i * (XA - XB).
      const double R[4] = {sAA - sAB, sA - sB, sBB - sAB, sB - sA};
      for (int i = 0; i < m; ++i) {
        rhs[idx[std::size_t(i)]] -= w * R[kind[std::size_t(i)]];
        for (int j = 0; j < m; ++j) trip.emplace_back(idx[std::size_t(i)], idx[std::size_t(j)], w * M[kind[std::size_t(i)]][kind[std::size_t(j)]]);
      }
    }
    Eigen::SparseMatrix<double> A(n, n);
    A.setFromTriplets(trip.begin(), trip.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
    if (solver.info() != Eigen::Success) continue;  // cannot happen: A is SPD by the regularisers
    const Eigen::VectorXd x = solver.solve(rhs);
    for (std::uint32_t t = 0; t < tileCount; ++t) {
      if (options.solveGains) result[t].gain[c] = 1 + x[gIdx(t)];
      result[t].offset[c] = x[oIdx(t)];
    }
  }
  return result;
}

TileCorrection solveTileField(const Mesh& mesh, std::uint32_t tile, const std::vector<GainOffset>& graph,
                              const std::vector<const BorderLink*>& links, const FieldOptions& options) {
  TileCorrection out;
  const double s = std::clamp(options.strength, 0.0, 1.0);
  if (tile < graph.size()) {
    out.lowFrequency = graph[tile];
    for (std::size_t c = 0; c < 3; ++c) {
      out.lowFrequency.gain[c] = 1 + s * (out.lowFrequency.gain[c] - 1);
      out.lowFrequency.offset[c] *= s;
    }
  }
  out.vertexOffset.assign(mesh.vertexCount(), Lab{0, 0, 0});
  const GainOffset own = tile < graph.size() ? graph[tile] : GainOffset{};

  std::uint32_t nw = 0;
  const auto weld = detail::weldExact(mesh, nw);
  const std::size_t nt = mesh.triangleCount();

  // Data rows first: no samples -> no field.
  struct Row {
    SurfacePoint at;
    std::array<std::uint32_t, 3> v;
    std::array<float, 3> b;
    Lab target;
  };
  std::vector<Row> rows;
  for (const BorderLink* l : links) {
    if (!l || (l->tileA != tile && l->tileB != tile) || l->tileA == l->tileB) continue;
    const bool isA = l->tileA == tile;
    const std::uint32_t other = isA ? l->tileB : l->tileA;
    const GainOffset og = other < graph.size() ? graph[other] : GainOffset{};
    for (const BorderSample& smp : l->samples.samples) {
      const SurfacePoint& p = isA ? smp.a : smp.b;
      if (p.triangle >= nt) continue;
      const Lab mine = own.apply(isA ? smp.labA : smp.labB);
      const Lab theirs = og.apply(isA ? smp.labB : smp.labA);
      Row r;
      r.at = p;
      for (int k = 0; k < 3; ++k) r.v[std::size_t(k)] = weld[mesh.indices[3 * std::size_t(p.triangle) + k]];
      r.b = p.bary;
      for (std::size_t c = 0; c < 3; ++c) r.target[c] = 0.5f * (theirs[c] - mine[c]);
      rows.push_back(r);
    }
  }
  if (rows.empty() || nw == 0) return out;

  // Screening length and vertex areas.
  const Box3 box = mesh.bounds();
  double ell = options.falloff;
  if (ell <= 0) ell = 0.25 * std::max(box.max[0] - box.min[0], box.max[1] - box.min[1]);
  ell = std::max(ell, 1e-6);
  std::vector<double> area(nw, 0.0);
  std::vector<std::uint64_t> edges;
  edges.reserve(nt * 3);
  for (std::size_t t = 0; t < nt; ++t) {
    std::array<std::uint32_t, 3> w{};
    std::array<std::array<double, 3>, 3> p{};
    for (int k = 0; k < 3; ++k) {
      w[std::size_t(k)] = weld[mesh.indices[3 * t + std::size_t(k)]];
      p[std::size_t(k)] = detail::position(mesh, mesh.indices[3 * t + std::size_t(k)]);
    }
    const std::array<double, 3> e1{p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]};
    const std::array<double, 3> e2{p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]};
    const double cx = e1[1] * e2[2] - e1[2] * e2[1], cy = e1[2] * e2[0] - e1[0] * e2[2], cz = e1[0] * e2[1] - e1[1] * e2[0];
    const double a = 0.5 * std::sqrt(cx * cx + cy * cy + cz * cz);
    for (int k = 0; k < 3; ++k) {
      area[w[std::size_t(k)]] += a / 3;
      std::uint64_t u = w[std::size_t(k)], v = w[std::size_t((k + 1) % 3)];
      if (u == v) continue;
      if (u > v) std::swap(u, v);
      edges.push_back((u << 32) | v);
    }
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());

  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(edges.size() * 4 + nw + rows.size() * 9);
  for (std::uint64_t e : edges) {
    const auto u = Eigen::Index(e >> 32), v = Eigen::Index(e & 0xffffffffu);
    trip.emplace_back(u, u, 1.0);
    trip.emplace_back(v, v, 1.0);
    trip.emplace_back(u, v, -1.0);
    trip.emplace_back(v, u, -1.0);
  }
  // Screening keeps the system definite even on vertices without data; 1e-9 guards zero-area ones.
  for (std::uint32_t v = 0; v < nw; ++v) trip.emplace_back(v, v, area[v] / (ell * ell) + 1e-9);
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(nw, 3);
  const double wd = options.dataWeight;
  for (const Row& r : rows) {
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) trip.emplace_back(r.v[std::size_t(i)], r.v[std::size_t(j)], wd * r.b[std::size_t(i)] * r.b[std::size_t(j)]);
      for (std::size_t c = 0; c < 3; ++c) rhs(r.v[std::size_t(i)], Eigen::Index(c)) += wd * r.b[std::size_t(i)] * r.target[c];
    }
  }
  Eigen::SparseMatrix<double> A(nw, nw);
  A.setFromTriplets(trip.begin(), trip.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
  if (solver.info() != Eigen::Success) return out;
  const Eigen::MatrixXd f = solver.solve(rhs);
  for (std::size_t v = 0; v < mesh.vertexCount(); ++v)
    for (std::size_t c = 0; c < 3; ++c) out.vertexOffset[v][c] = float(s * f(weld[v], Eigen::Index(c)));
  if (options.splatResidual) {
    out.splats.reserve(rows.size());
    for (const Row& r : rows) {
      Splat sp;
      sp.at = r.at;
      for (std::size_t c = 0; c < 3; ++c) {
        double fit = 0;
        for (std::size_t k = 0; k < 3; ++k) fit += r.b[k] * f(r.v[k], Eigen::Index(c));
        sp.residual[c] = float(s * (r.target[c] - fit));
      }
      out.splats.push_back(sp);
    }
  }
  return out;
}

}  // namespace citylod::colour

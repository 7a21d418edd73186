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
#include <Eigen/SparseLU>
#include <functional>
#include <algorithm>
#include <cmath>

#include "stages/colour/colour.h"
#include "stages/colour/internal.h"
#include "stages/colour/lab.h"

namespace citylod::colour {
namespace {
constexpr std::array<double, 3> kPivot{50, 0, 0};

const double kLogPivot = std::log(0.5 + kLogDelta);

// X = log(v + d) - P of a Lab colour's sRGB channels.
std::array<double, 3> logRgb(const Lab& x) {
  const auto rgb = labToSrgb(x);
  std::array<double, 3> r{};
  for (std::size_t c = 0; c < 3; ++c) r[c] = std::log(double(rgb[c]) + kLogDelta) - kLogPivot;
  return r;
}
}  // namespace

float GainOffset::applyRgb(std::size_t c, float v) const {
  const double X = std::log(double(v) + kLogDelta) - kLogPivot;
  return float(std::clamp(std::exp(rgbGamma[c] * X + rgbLogGain[c] + kLogPivot) - kLogDelta, 0.0, 1.0));
}

bool GainOffset::hasRgb(double eps) const {
  for (std::size_t c = 0; c < 3; ++c)
    if (std::abs(rgbGamma[c] - 1) > eps || std::abs(rgbLogGain[c]) > eps) return true;
  return false;
}

Lab GainOffset::apply(const Lab& in) const {
  Lab x = in;
  if (hasRgb()) {
    const auto rgb = labToSrgb(in);
    x = srgbToLab(applyRgb(0, rgb[0]), applyRgb(1, rgb[1]), applyRgb(2, rgb[2]));
  }
  Lab r{};
  for (std::size_t c = 0; c < 3; ++c) r[c] = float(gain[c] * (x[c] - kPivot[c]) + kPivot[c] + offset[c]);
  return r;
}

bool GainOffset::identity(double eps) const {
  if (hasRgb(eps)) return false;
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

std::vector<char> inlierMask(const BorderSamples& bs, double k, double floor) {
  const auto& ss = bs.samples;
  std::vector<char> keep(ss.size(), 1);
  if (ss.size() < 8) return keep;
  for (std::size_t c = 0; c < 3; ++c) {
    std::vector<double> d(ss.size());
    for (std::size_t i = 0; i < ss.size(); ++i) d[i] = double(ss[i].labA[c]) - double(ss[i].labB[c]);
    auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
      return v[v.size() / 2];
    };
    const double med = median(d);
    std::vector<double> dev(d.size());
    for (std::size_t i = 0; i < d.size(); ++i) dev[i] = std::abs(d[i] - med);
    const double limit = k * std::max(1.4826 * median(dev), floor);
    for (std::size_t i = 0; i < d.size(); ++i)
      if (dev[i] > limit) keep[i] = 0;
  }
  return keep;
}

LinkMoments momentsOf(const BorderLink& link) {
  LinkMoments m;
  m.tileA = link.tileA;
  m.tileB = link.tileB;
  const std::vector<char> keep = inlierMask(link.samples);
  BorderLink kept;
  for (std::size_t i = 0; i < keep.size(); ++i)
    if (keep[i]) kept.samples.samples.push_back(link.samples.samples[i]);
  m.count = double(kept.samples.samples.size());
  for (const BorderSample& s : kept.samples.samples)
    for (std::size_t c = 0; c < 3; ++c) {
      const double xa = double(s.labA[c]) - kPivot[c], xb = double(s.labB[c]) - kPivot[c];
      auto& q = m.sums[c];
      q[0] += xa, q[1] += xb, q[2] += xa * xa, q[3] += xb * xb, q[4] += xa * xb;
    }
  for (const BorderSample& s : kept.samples.samples) {
    const auto xa = logRgb(s.labA), xb = logRgb(s.labB);
    for (std::size_t c = 0; c < 3; ++c) {
      auto& q = m.logSums[c];
      q[0] += xa[c], q[1] += xb[c], q[2] += xa[c] * xa[c], q[3] += xb[c] * xb[c], q[4] += xa[c] * xb[c];
    }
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
  auto usable = [&](const LinkMoments& l) {
    return l.count >= double(options.minSamples) && l.tileA != l.tileB && l.tileA < tileCount && l.tileB < tileCount;
  };
  bool logModel = options.model == GraphOptions::Model::LogRgb;
  if (options.model == GraphOptions::Model::Auto)
    for (const LinkMoments& l : links)
      if (usable(l) && l.sums[1][2] + l.sums[1][3] + l.sums[2][2] + l.sums[2][3] > 1e-6 * l.count) logModel = true;
  // LogRgb: connected components (union-find) of tiles joined by a usable border; each component
  // with 2+ tiles gets two constraints, sum of its gain deviations = 0 and sum of its offsets = 0.
  std::vector<std::uint32_t> comp(tileCount);
  std::vector<Eigen::Index> compRow(tileCount, -1);
  Eigen::Index constraints = 0;
  if (logModel) {
    for (std::uint32_t t = 0; t < tileCount; ++t) comp[t] = t;
    std::function<std::uint32_t(std::uint32_t)> find = [&](std::uint32_t t) {
      while (comp[t] != t) t = comp[t] = comp[comp[t]];
      return t;
    };
    std::vector<char> linked(tileCount, 0);
    for (const LinkMoments& l : links)
      if (usable(l)) {
        linked[l.tileA] = linked[l.tileB] = 1;
        const std::uint32_t a = find(l.tileA), b = find(l.tileB);
        if (a != b) comp[std::max(a, b)] = std::min(a, b);
      }
    for (std::uint32_t t = 0; t < tileCount; ++t) {
      comp[t] = find(t);
      if (linked[t] && compRow[comp[t]] < 0) compRow[comp[t]] = constraints++;
    }
  }
  const bool gains = options.solveGains || logModel;
  const int per = gains ? 2 : 1;  // unknowns per tile: [gain,] offset
  const Eigen::Index nTiles = Eigen::Index(tileCount) * per;
  const Eigen::Index n = nTiles + 2 * constraints;
  for (std::size_t c = 0; c < 3; ++c) {
    std::vector<Eigen::Triplet<double>> trip;
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n);
    auto gIdx = [&](std::uint32_t t) { return Eigen::Index(t) * per; };
    auto oIdx = [&](std::uint32_t t) { return Eigen::Index(t) * per + per - 1; };
    for (std::uint32_t t = 0; t < tileCount; ++t) {
      if (gains) trip.emplace_back(gIdx(t), gIdx(t), logModel ? options.logGainWeight : options.gainWeight);
      trip.emplace_back(oIdx(t), oIdx(t), options.offsetWeight);
      // Unknown gain is g = 1 + dg; we solve for dg so the regulariser's rhs is 0.
      if (logModel && compRow[comp[t]] >= 0) {  // Lagrange multipliers of the component's anchors
        const Eigen::Index rg = nTiles + 2 * compRow[comp[t]], ro = rg + 1;
        trip.emplace_back(rg, gIdx(t), 1.0), trip.emplace_back(gIdx(t), rg, 1.0);
        trip.emplace_back(ro, oIdx(t), 1.0), trip.emplace_back(oIdx(t), ro, 1.0);
      }
    }
    for (const LinkMoments& l : links) {
      if (!usable(l)) continue;
      // Per sample the residual is dgA XA + oA - dgB XB - oB + (XA - XB), X = x - pivot; each
      // border weighs 1 in total (w = 1/count). Its normal equations from the moments:
      const double w = 1.0 / l.count;
      const auto& q = logModel ? l.logSums[c] : l.sums[c];
      const double sA = q[0], sB = q[1], sAA = q[2], sBB = q[3], sAB = q[4], cnt = l.count;
      std::array<Eigen::Index, 4> idx{};
      std::array<int, 4> kind{};  // 0 gA, 1 oA, 2 gB, 3 oB
      int m = 0;
      if (gains) idx[std::size_t(m)] = gIdx(l.tileA), kind[std::size_t(m++)] = 0;
      idx[std::size_t(m)] = oIdx(l.tileA), kind[std::size_t(m++)] = 1;
      if (gains) idx[std::size_t(m)] = gIdx(l.tileB), kind[std::size_t(m++)] = 2;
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
    Eigen::VectorXd x;
    if (constraints == 0) {
      Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
      if (solver.info() != Eigen::Success) continue;  // cannot happen: A is SPD by the regularisers
      x = solver.solve(rhs);
    } else {  // KKT system with the anchors: symmetric indefinite, LU
      A.makeCompressed();
      Eigen::SparseLU<Eigen::SparseMatrix<double>, Eigen::COLAMDOrdering<int>> solver;
      solver.compute(A);
      if (solver.info() != Eigen::Success) continue;
      x = solver.solve(rhs);
    }
    for (std::uint32_t t = 0; t < tileCount; ++t) {
      if (logModel) {
        result[t].rgbGamma[c] = 1 + x[gIdx(t)];
        result[t].rgbLogGain[c] = x[oIdx(t)];
        continue;
      }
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
      out.lowFrequency.rgbGamma[c] = 1 + s * (out.lowFrequency.rgbGamma[c] - 1);
      out.lowFrequency.rgbLogGain[c] *= s;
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
    // All samples, outliers included: the field and the band solve are local, and what they fit is
    // exactly the seam (inlierMask only keeps outliers from bending the tile-wide graph solve).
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

// simplifyMesh's collapse passes (working.h): per pass, every allowed edge collapse costed by
// the merged quadric at its target, sorted, and the cheapest mutually independent ones applied
// while they flip no normal and make no triangle worse than the aspect bound.
#include <algorithm>
#include <cmath>
#include <cstring>

#include "stages/simplify/working.h"

namespace citylod::simplify_detail {

namespace {

struct Candidate {
  std::uint32_t from;  ///< wedge that moves
  std::uint32_t to;    ///< wedge it moves onto
  double cost;         ///< merged quadric at the target
};

/// Stable counting sort on the top 16 bits of the float cost (exponent + 7 mantissa bits):
/// the exact order inside 1% of cost does not matter, determinism does.
void sortCandidates(const std::vector<Candidate>& cands, std::vector<std::uint32_t>& order,
                    std::vector<std::uint32_t>& keys, std::vector<std::uint32_t>& hist) {
  const std::size_t n = cands.size();
  keys.resize(n);
  hist.assign(1u << 16, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const float f = float(cands[i].cost);
    std::uint32_t bits;
    std::memcpy(&bits, &f, 4);
    keys[i] = (bits >> 16) & 0x7fff;
    ++hist[keys[i]];
  }
  std::uint32_t sum = 0;
  for (auto& h : hist) {
    const std::uint32_t c = h;
    h = sum;
    sum += c;
  }
  order.resize(n);
  for (std::size_t i = 0; i < n; ++i) order[hist[keys[i]]++] = std::uint32_t(i);
}

/// The pass state the one-ring check reads.
struct Pass {
  const Working& w;
  const std::vector<std::uint32_t>& remap;
  const Csr& around;  ///< triangles around each position
  double cosMax;      ///< maxNormalFlipCos
  double minQ;        ///< minTriangleQuality
};

// Would moving position pa onto pb flip a normal or make a bad triangle in pa's one-ring?
bool ringOk(const Pass& s, std::uint32_t pa, std::uint32_t pb) {
  const auto& pos = s.w.pos;
  const auto& posId = s.w.posId;
  const auto& idx = s.w.idx;
  const auto& remap = s.remap;
  const auto& around = s.around;
  const double cosMax = s.cosMax;
  const double minQ = s.minQ;
  const double* a = &pos[3 * std::size_t(pa)];
  const double* b = &pos[3 * std::size_t(pb)];
  for (std::uint32_t i = around.offsets[pa]; i < around.offsets[pa + 1]; ++i) {
    const std::size_t t = 3 * std::size_t(around.items[i]);
    std::uint32_t q[3];
    int k0 = -1;
    for (int k = 0; k < 3; ++k) {
      q[k] = posId[remap[idx[t + k]]];
      if (q[k] == pa) k0 = k;
    }
    if (k0 < 0 || q[0] == pb || q[1] == pb || q[2] == pb) continue;  // collapses away
    const double* x = &pos[3 * std::size_t(q[(k0 + 1) % 3])];
    const double* y = &pos[3 * std::size_t(q[(k0 + 2) % 3])];
    double n0[3], n1[3];
    triNormal(a, x, y, n0);
    triNormal(b, x, y, n1);
    // Normal turn: dot(n0, n1) < cosMax |n0||n1|, without square roots.
    const double l0 = dot3(n0, n0), l1 = dot3(n1, n1), d = dot3(n0, n1);
    if (l0 > 0 && l1 > 0 && (cosMax >= 0 ? (d < 0 || d * d < cosMax * cosMax * l0 * l1)
                                          : (d < 0 && d * d > cosMax * cosMax * l0 * l1)))
      return false;
    if (minQ > 0) {
      // quality 2*sqrt(3)|n| / s < minQ  <=>  12 |n|^2 < (minQ s)^2
      double e[3];
      sub3(x, b, e);
      double s1 = dot3(e, e);
      sub3(y, x, e);
      s1 += dot3(e, e);
      sub3(b, y, e);
      s1 += dot3(e, e);
      if (12 * l1 < minQ * minQ * s1 * s1) {
        sub3(x, a, e);
        double s0 = dot3(e, e);
        sub3(y, x, e);
        s0 += dot3(e, e);
        sub3(a, y, e);
        s0 += dot3(e, e);
        // new worse than the bound and worse than before: |n1|/s1 < |n0|/s0
        if (l1 * s0 * s0 < l0 * s1 * s1) return false;
      }
    }
  }
  return true;
}

/// Every allowed collapse of the current triangles (one direction per edge, the cheaper one).
void collectCandidates(const Working& w, std::vector<Candidate>& cands) {
  const auto& idx = w.idx;
  const auto& posId = w.posId;
  const auto& kind = w.kind;
  const auto& loop = w.loop;
  const auto& loopback = w.loopback;
  const auto& quadric = w.quadric;
  const auto& pos = w.pos;
  cands.clear();
  for (std::size_t t = 0; t < idx.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = idx[t + k], b = idx[t + (k + 1) % 3];
      const std::uint32_t pa = posId[a], pb = posId[b];
      const std::uint8_t ka = kind[pa], kb = kind[pb];
      // Edges with a manifold or seam end exist in both directions: take one.
      if ((ka == kManifold || ka == kSeam || kb == kManifold || kb == kSeam) && pb < pa) continue;
      const bool ab = ka == kManifold || ((ka == kBorder || ka == kSeam) && (kb == ka || kb == kLocked) && loop[a] == b);
      const bool ba = kb == kManifold || ((kb == kBorder || kb == kSeam) && (ka == kb || ka == kLocked) && loopback[b] == a);
      if (!ab && !ba) continue;
      Quadric sum = quadric[pa];
      addQuadric(sum, quadric[pb]);
      const double cab = ab ? evalQuadric(sum, &pos[3 * std::size_t(pb)]) : HUGE_VAL;
      const double cba = ba ? evalQuadric(sum, &pos[3 * std::size_t(pa)]) : HUGE_VAL;
      if (cab <= cba) cands.push_back({a, b, cab});
      else cands.push_back({b, a, cba});
    }
}

}  // namespace

CollapseOutcome collapsePasses(Working& w, std::size_t target, double maxCost, double maxNormalFlipCos,
                               double minTriangleQuality) {
  CollapseOutcome result;
  auto& idx = w.idx;
  const auto& posId = w.posId;
  const auto& kind = w.kind;
  auto& loop = w.loop;
  auto& loopback = w.loopback;
  auto& quadric = w.quadric;
  const auto& wedgeNext = w.wedgeNext;
  const auto& loopVertices = w.loopVertices;
  const std::size_t nv = w.nv;
  const std::uint32_t np = w.np;
  std::vector<std::uint32_t> remap(nv);
  for (std::uint32_t v = 0; v < nv; ++v) remap[v] = v;
  std::vector<std::uint8_t> passLocked(np, 0);
  std::vector<std::uint32_t> touched;
  std::vector<Candidate> cands;
  std::vector<std::uint32_t> order, keys, hist;
  Csr around;
  double worst = 0;
  bool stalled = false;
  const Pass pass{w, remap, around, maxNormalFlipCos, minTriangleQuality};

  while (idx.size() / 3 > target) {
    const std::size_t nt = idx.size() / 3;
    buildTriangleLists(idx, np, [&](std::uint32_t v) { return posId[v]; }, around);
    collectCandidates(w, cands);
    if (cands.empty()) {
      stalled = true;
      break;
    }
    sortCandidates(cands, order, keys, hist);

    const std::size_t triGoal = nt - target;
    const std::size_t edgeGoal = triGoal / 2;
    double passLimit = maxCost;
    if (edgeGoal < cands.size()) passLimit = std::min(passLimit, 1.5 * cands[order[edgeGoal]].cost);

    std::size_t removed = 0, collapses = 0;
    auto perform = [&](double limit) {
      for (std::uint32_t oi : order) {
        const Candidate& c = cands[oi];
        if (c.cost > limit || removed >= triGoal) break;
        const std::uint32_t pa = posId[c.from], pb = posId[c.to];
        if (passLocked[pa] || passLocked[pb]) continue;
        std::uint32_t s0 = kNone, s1 = kNone;
        if (kind[pa] == kSeam) {
          // The other wedge follows along the other side of the seam.
          s0 = wedgeNext[c.from];
          s1 = loop[c.from] == c.to ? loopback[s0] : loop[s0];
          if (!valid(s1) || posId[s1] != pb) continue;
        }
        if (!ringOk(pass, pa, pb)) continue;
        addQuadric(quadric[pb], quadric[pa]);
        remap[c.from] = c.to;
        if (s0 != kNone) remap[s0] = s1;
        passLocked[pa] = passLocked[pb] = 1;
        touched.push_back(pa);
        touched.push_back(pb);
        removed += kind[pa] == kBorder ? 1 : 2;
        worst = std::max(worst, c.cost);
        ++collapses;
      }
    };
    perform(passLimit);
    // The cheap candidates may all be blocked (flips, aspect): then allow the dearer ones.
    if (collapses == 0 && passLimit < maxCost) perform(maxCost);
    for (auto p : touched) passLocked[p] = 0;
    touched.clear();
    ++result.passes;
    if (collapses == 0) {
      // Either every remaining collapse costs more than the bound, or none is allowed.
      stalled = !(maxCost < HUGE_VAL && cands[order.front()].cost > maxCost);
      result.reachedMaxError = !stalled;
      break;
    }
    for (auto& v : idx) v = remap[v];
    w.compactTriangles();
    // Follow the border/seam loops past collapsed vertices.
    for (std::uint32_t v : loopVertices) {
      const std::uint32_t l = loop[v];
      if (valid(l) && remap[l] != l) loop[v] = remap[l] != v ? remap[l] : valid(loop[l]) ? remap[loop[l]] : loop[l];
      const std::uint32_t lb = loopback[v];
      if (valid(lb) && remap[lb] != lb)
        loopback[v] = remap[lb] != v ? remap[lb] : valid(loopback[lb]) ? remap[loopback[lb]] : loopback[lb];
    }
  }
  result.worst = worst;
  result.stalled = stalled;
  return result;
}

}  // namespace citylod::simplify_detail

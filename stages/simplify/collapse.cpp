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

/// The worst |n|^2 / s^2 (n the doubled-area normal, s the sum of squared edge lengths; 0 for a
/// triangle of zero area) of the triangles around pa, before the collapse.
double worstRingQuality(const Pass& s, std::uint32_t pa) {
  const auto& pos = s.w.pos;
  double worst = HUGE_VAL;
  for (std::uint32_t i = s.around.offsets[pa]; i < s.around.offsets[pa + 1]; ++i) {
    const std::size_t t = 3 * std::size_t(s.around.items[i]);
    std::uint32_t q[3];
    for (int k = 0; k < 3; ++k) q[k] = s.w.posId[s.remap[s.w.idx[t + k]]];
    if (q[0] == q[1] || q[1] == q[2] || q[2] == q[0] || (q[0] != pa && q[1] != pa && q[2] != pa))
      continue;  // collapsed earlier, or no longer around pa
    const double* p[3];
    for (int k = 0; k < 3; ++k) p[k] = &pos[3 * std::size_t(q[k])];
    double n[3], e[3];
    triNormal(p[0], p[1], p[2], n);
    double sum = 0;
    for (int k = 0; k < 3; ++k) {
      sub3(p[(k + 1) % 3], p[k], e);
      sum += dot3(e, e);
    }
    worst = std::min(worst, sum > 0 ? dot3(n, n) / (sum * sum) : 0.0);
  }
  return worst == HUGE_VAL ? 0.0 : worst;
}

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
  double ringWorst = -1;  // worstRingQuality(s, pa), computed when first needed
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
        // New worse than the bound and worse than before (|n1|/s1 < |n0|/s0): refused only if also
        // worse than the worst triangle of pa's one-ring before the collapse. A ring that holds a
        // sliver (the re-cut's, a producer's) may then trade one bad triangle for another no
        // worse, instead of freezing every collapse near it.
        if (l1 * s0 * s0 < l0 * s1 * s1) {
          if (ringWorst < 0) ringWorst = worstRingQuality(s, pa);
          if (l1 < ringWorst * s1 * s1) return false;
        }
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

/// The forced passes' candidates: every position that must go and still has triangles, onto
/// each neighbour across an open edge (either direction; a border that touches itself has
/// several), or onto any neighbour where it has no open edge left (collapses elsewhere zipped
/// its border shut: double layers, slivers standing in the side), each costed. `posOut`: the
/// current position half-edges.
void collectForced(const Working& w, const std::vector<std::uint8_t>& mustRemove, const Csr& posOut,
                   std::vector<std::uint8_t>& hasOpen, std::vector<Candidate>& cands) {
  const auto& posId = w.posId;
  const auto& idx = w.idx;
  cands.clear();
  hasOpen.assign(w.np, 0);
  for (std::size_t t = 0; t < idx.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t pa = posId[idx[t + k]], pb = posId[idx[t + (k + 1) % 3]];
      if (!posOut.contains(pb, pa)) hasOpen[pa] = hasOpen[pb] = 1;
    }
  auto add = [&](std::uint32_t from, std::uint32_t to) {
    const std::uint32_t p = posId[from], q = posId[to];
    Quadric sum = w.quadric[p];
    addQuadric(sum, w.quadric[q]);
    cands.push_back({from, to, evalQuadric(sum, &w.pos[3 * std::size_t(q)])});
  };
  for (std::size_t t = 0; t < idx.size(); t += 3)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = idx[t + k], b = idx[t + (k + 1) % 3];
      const std::uint32_t pa = posId[a], pb = posId[b];
      if (!mustRemove[pa] && !mustRemove[pb]) continue;
      const bool open = !posOut.contains(pb, pa);
      if (mustRemove[pa] && (open || !hasOpen[pa])) add(a, b);
      if (mustRemove[pb] && (open || !hasOpen[pb])) add(b, a);
    }
}

}  // namespace

CollapseOutcome collapsePasses(Working& w, std::size_t target, double maxCost, double maxNormalFlipCos,
                               double minTriangleQuality, const std::vector<std::uint8_t>& mustRemove) {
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
  const Pass lenient{w, remap, around, std::min(maxNormalFlipCos, 0.0), 0.0};

  // A locked position must keep a triangle: a collapse takes the triangles holding both of its
  // ends, and a locked third corner that would lose its last one this pass blocks it (its
  // vertex would vanish from the output; on a footprint side, the neighbour node keeps it), as
  // does a locked target whose triangles and the moving vertex's would all go (a double-sided
  // pair). commit: count the triangles lost instead (per position, this pass).
  std::vector<std::uint32_t> lost(np, 0);
  std::vector<std::uint32_t> lostTouched;
  std::vector<std::uint32_t> thirds;
  auto lose = [&](std::uint32_t x) {
    if (lost[x]++ == 0) lostTouched.push_back(x);
  };
  auto keepsLocked = [&](std::uint32_t pa, std::uint32_t pb, bool commit) {
    thirds.clear();
    std::uint32_t vanish = 0;
    for (std::uint32_t i = around.offsets[pa]; i < around.offsets[pa + 1]; ++i) {
      const std::size_t t = 3 * std::size_t(around.items[i]);
      std::uint32_t q[3];
      bool hasA = false, hasB = false;
      for (int k = 0; k < 3; ++k) {
        q[k] = posId[remap[idx[t + k]]];
        hasA |= q[k] == pa;
        hasB |= q[k] == pb;
      }
      if (!hasA || !hasB) continue;
      ++vanish;
      for (const std::uint32_t x : q)
        if (x != pa && x != pb) thirds.push_back(x);
    }
    auto count = [&](std::uint32_t x) { return around.offsets[x + 1] - around.offsets[x]; };
    if (commit) {
      for (const std::uint32_t x : thirds) lose(x);
      for (std::uint32_t k = 0; k < vanish; ++k) lose(pa), lose(pb);
      return true;
    }
    if (kind[pb] == kLocked && count(pa) + count(pb) <= lost[pa] + lost[pb] + 2 * vanish) return false;
    // Each corner with all the triangles it loses here.
    std::sort(thirds.begin(), thirds.end());
    for (std::size_t i = 0; i < thirds.size();) {
      std::size_t j = i;
      while (j < thirds.size() && thirds[j] == thirds[i]) ++j;
      const std::uint32_t x = thirds[i];
      if (kind[x] == kLocked && count(x) <= lost[x] + (j - i)) return false;
      i = j;
    }
    return true;
  };

  // Applies the candidates in `order` up to `limit` (and `triGoal` triangles removed), one
  // collapse per position a pass. Returns the collapses made.
  std::size_t removed = 0;
  auto perform = [&](double limit, std::size_t triGoal, const Pass* checks, bool guardLocked = true) {
    std::size_t collapses = 0;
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
      if (checks && !ringOk(*checks, pa, pb)) continue;
      if (guardLocked && !keepsLocked(pa, pb, false)) continue;
      keepsLocked(pa, pb, true);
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
    return collapses;
  };
  // After a pass: the triangles rewritten, the border/seam loops followed past collapsed vertices.
  auto finishPass = [&] {
    for (auto p : touched) passLocked[p] = 0;
    touched.clear();
    for (auto p : lostTouched) lost[p] = 0;
    lostTouched.clear();
    ++result.passes;
    for (auto& v : idx) v = remap[v];
    w.compactTriangles();
    for (std::uint32_t v : loopVertices) {
      const std::uint32_t l = loop[v];
      if (valid(l) && remap[l] != l) loop[v] = remap[l] != v ? remap[l] : valid(loop[l]) ? remap[loop[l]] : loop[l];
      const std::uint32_t lb = loopback[v];
      if (valid(lb) && remap[lb] != lb)
        loopback[v] = remap[lb] != v ? remap[lb] : valid(loopback[lb]) ? remap[loopback[lb]] : loopback[lb];
    }
  };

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

    removed = 0;
    std::size_t collapses = perform(passLimit, triGoal, &pass);
    // The cheap candidates may all be blocked (flips, aspect): then allow the dearer ones.
    if (collapses == 0 && passLimit < maxCost) collapses = perform(maxCost, triGoal, &pass);
    if (collapses == 0) {
      // Either every remaining collapse costs more than the bound, or none is allowed.
      for (auto p : touched) passLocked[p] = 0;
      touched.clear();
      ++result.passes;
      stalled = !(maxCost < HUGE_VAL && cands[order.front()].cost > maxCost);
      result.reachedMaxError = !stalled;
      break;
    }
    finishPass();
  }

  if (!mustRemove.empty()) {
    // The positions that must go and are still there: collapsed along their border, cheapest
    // first, until none is left or none can move.
    Csr posOut;
    std::vector<std::uint8_t> hasOpen;
    while (true) {
      buildTriangleLists(idx, np, [&](std::uint32_t v) { return posId[v]; }, around);
      buildHalfEdges(idx, np, [&](std::uint32_t v) { return posId[v]; }, posOut);
      collectForced(w, mustRemove, posOut, hasOpen, cands);
      if (cands.empty()) break;
      sortCandidates(cands, order, keys, hist);
      // The one-ring checks as set, then a normal turn below 90 degrees without the aspect
      // bound, then none: a vertex left here would be a T-junction with the node across the
      // side. Last, a locked corner may lose its last triangle: an isolated piece of one or two
      // triangles with a kept vertex and one that must go cannot keep both (the piece goes;
      // the neighbour's vertex there may then have no twin). Both counted as unchecked.
      removed = 0;
      std::size_t collapses = perform(HUGE_VAL, ~std::size_t(0), &pass);
      if (collapses == 0) collapses = perform(HUGE_VAL, ~std::size_t(0), &lenient);
      if (collapses == 0) {
        collapses = perform(HUGE_VAL, ~std::size_t(0), nullptr);
        if (collapses == 0) collapses = perform(HUGE_VAL, ~std::size_t(0), nullptr, false);
        result.mustRemoveUnchecked += collapses;
      }
      if (collapses == 0) {
        for (auto p : touched) passLocked[p] = 0;
        touched.clear();
        break;
      }
      finishPass();
    }
    buildTriangleLists(idx, np, [&](std::uint32_t v) { return posId[v]; }, around);
    for (std::uint32_t p = 0; p < np; ++p) {
      if (!mustRemove[p]) continue;
      ++result.mustRemove;
      if (around.offsets[p] != around.offsets[p + 1]) ++result.mustRemoveLeft;
    }
  }
  result.worst = worst;
  result.stalled = stalled;
  return result;
}

}  // namespace citylod::simplify_detail

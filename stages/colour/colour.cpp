// Colour stage drivers: candidate borders, a bounded-memory reference loop over tile pairs, and the
// per-tile "solve field + apply" step. The method itself is in border.cpp, solve.cpp and apply.cpp;
// see README.md.
#include "stages/colour/colour.h"
#include "stages/colour/internal.h"

#include <algorithm>
#include <list>
#include <map>

namespace citylod::colour {

std::vector<std::pair<std::uint32_t, std::uint32_t>> candidatePairs(const std::vector<Box3>& bounds, double tolerance) {
  std::vector<std::uint32_t> order;
  for (std::uint32_t i = 0; i < bounds.size(); ++i)
    if (!bounds[i].empty()) order.push_back(i);
  std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
    return bounds[a].min[0] != bounds[b].min[0] ? bounds[a].min[0] < bounds[b].min[0] : a < b;
  });
  std::vector<std::pair<std::uint32_t, std::uint32_t>> out;
  for (std::size_t i = 0; i < order.size(); ++i) {
    const Box3& a = bounds[order[i]];
    for (std::size_t j = i + 1; j < order.size(); ++j) {
      const Box3& b = bounds[order[j]];
      if (b.min[0] > a.max[0] + tolerance) break;
      bool overlap = true;
      for (int k = 1; k < 3; ++k)
        if (b.min[k] > a.max[k] + tolerance || a.min[k] > b.max[k] + tolerance) overlap = false;
      if (overlap) out.emplace_back(std::min(order[i], order[j]), std::max(order[i], order[j]));
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<BorderLink> collectBorders(const std::vector<Box3>& bounds, const std::function<Mesh(std::uint32_t)>& readTile,
                                       const BorderOptions& options, std::size_t cacheTiles) {
  struct Entry {
    std::uint32_t tile;
    std::unique_ptr<Mesh> mesh;
    std::unique_ptr<TileSampler> sampler;
  };
  std::list<Entry> cache;  // most recent first
  auto get = [&](std::uint32_t t) -> const TileSampler& {
    for (auto it = cache.begin(); it != cache.end(); ++it)
      if (it->tile == t) {
        cache.splice(cache.begin(), cache, it);
        return *cache.front().sampler;
      }
    Entry e{t, std::make_unique<Mesh>(readTile(t)), nullptr};
    e.sampler = std::make_unique<TileSampler>(*e.mesh);
    cache.push_front(std::move(e));
    while (cache.size() > std::max<std::size_t>(cacheTiles, 2)) cache.pop_back();
    return *cache.front().sampler;
  };
  std::vector<BorderLink> links;
  for (const auto& [a, b] : candidatePairs(bounds, options.tolerance)) {
    const TileSampler& sa = get(a);
    const TileSampler& sb = get(b);  // never evicts `a`: capacity >= 2 and `a` is the most recent
    BorderLink l;
    l.tileA = a;
    l.tileB = b;
    l.samples = sampleBorder(sa, sb, options);
    if (!l.samples.samples.empty()) links.push_back(std::move(l));
  }
  return links;
}

TileCorrection balanceTile(Mesh& mesh, std::uint32_t tile, const std::vector<GainOffset>& graph,
                           const std::vector<BorderLink>& links, const ColourOptions& options, Diagnostics* diagnostics) {
  std::vector<const BorderLink*> mine;
  for (const BorderLink& l : links)
    if (l.tileA == tile || l.tileB == tile) mine.push_back(&l);
  TileCorrection c = solveTileField(mesh, tile, graph, mine, options.field);
  detail::releaseFreedMemory();  // the field's factorisation
  Diagnostics d = applyCorrection(mesh, c, options.apply);
  detail::releaseFreedMemory();  // the decoded textures, offsets and the band's factorisation
  if (diagnostics) diagnostics->merge(d);
  return c;
}

}  // namespace citylod::colour

// Sampled Hausdorff distance between two triangle meshes, for the honest geometric error of a
// parent node (issue 6 item 2).
//
// Definition. For meshes A and B, the one-sided sampled distance d(A -> B) is the largest
// distance from a sample point of A to the closest point of B's surface. The samples of A are
// all its vertices plus `samples` points drawn area-uniformly over its triangles (a fixed-seed
// generator, so the result is deterministic), then a second pass of `samples` more points on the
// triangles of A holding a sample at least as far as every 16th sample: the max of a simplified
// surface sits in a few small spots, which 20k uniform points on a Mars node missed by up to 18%
// (kLodAlgorithmVersion 14). The two-sided value is max(d(A -> B), d(B -> A)).
// Closest points come from the Embree BVH of stages/retexture (surface_query).
//
// In buildParent, A is the simplified parent and B the merge of its children (the finer level,
// i.e. exactly the input under the parent's footprint: the children's own overlaps and skirts
// included, no neighbour's). With the children's errors measured the same way against their
// own subtrees, the triangle inequality makes max(child error) + d(parent, children) an upper
// bound of the distance between the parent and the finest input under it, in both directions.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "engine/core/mesh.h"

namespace citylod {

struct SampledDistance {
  double max = 0;           ///< metres, largest sample distance (0 when `from` is empty)
  double mean = 0;          ///< metres, mean over the samples (NaN when measured max only)
  std::size_t samples = 0;  ///< points measured (vertices + area samples)
  std::size_t exact = 0;    ///< samples whose distance was computed (max only: the rest were below it)
  std::size_t refined = 0;  ///< points of the second pass (on the far faces; not in samples / exact / mean)
  double uniformMax = 0;    ///< the max of the first (vertices + uniform) pass alone
  std::array<double, 3> worst{0, 0, 0};  ///< the sample at `max` (the first one, in sample order)
};

struct HausdorffResult {
  SampledDistance forward;   ///< a -> b
  SampledDistance backward;  ///< b -> a
  double value() const { return forward.max > backward.max ? forward.max : backward.max; }
};

/// One-sided sampled distance from `from`'s surface to `to`'s surface (see the header comment).
/// An empty `to` with a non-empty `from` gives +infinity.
/// maxOnly: only max and worst are wanted (mean is NaN). Every 16th sample is measured exactly;
/// the largest of those, T, bounds the max from below, and a sample with a face strictly closer
/// than T (a query that stops at the first one) cannot reach it nor be the first sample at it,
/// so it is skipped; the rest are measured exactly. max and worst equal the full measurement's,
/// bit for bit, at a fraction of its cost (`exact` counts the samples measured).
SampledDistance sampledDistance(const Mesh& from, const Mesh& to, std::size_t samples, std::uint64_t seed,
                                bool maxOnly = false);

/// Two-sided sampled Hausdorff distance between a and b (maxOnly: as sampledDistance).
HausdorffResult sampledHausdorff(const Mesh& a, const Mesh& b, std::size_t samples, std::uint64_t seed,
                                 bool maxOnly = false);

}  // namespace citylod

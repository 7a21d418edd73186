// The pack queue stage (issue 4): lod jobs running at the same time hand their nodes' chart
// sets to one queue, which packs them together with one pack::packChartSets call — on the GPU
// one launch for the whole batch, the sets running concurrently on groups of thread blocks —
// instead of one launch per node. Results equal pack::packCharts per set, bit for bit
// (packChartSets' contract), so batching never changes the output.
//
// Batching: the first job to arrive leads a batch. It waits until `maxBatch` requests are in
// (at most one per lod worker: each waits for its result) or `linger` has passed, takes every
// pending request with the same options, packs them, hands each its result, and the next job to
// arrive leads the next batch. Used by the build when the GPU path is available (lod.pack_queue:
// auto), or always (on) / never (off).
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <exception>
#include <mutex>
#include <vector>

#include "stages/pack/pack.h"

namespace citylod {

struct PackQueueStats {
  std::size_t batches = 0;      ///< packChartSets calls
  std::size_t sets = 0;         ///< chart sets packed
  std::size_t largestBatch = 0; ///< sets in the largest call
  double packSeconds = 0;       ///< wall time inside packChartSets
};

class PackQueue {
 public:
  PackQueue(std::size_t maxBatch, std::chrono::microseconds linger);
  /// Packs `charts` (in a batch with other callers' sets); returns what
  /// pack::packCharts(charts, options) returns. Blocks until done; rethrows the batch's exception.
  pack::PackResult pack(const std::vector<pack::Chart>& charts, const pack::PackOptions& options);
  PackQueueStats stats() const;

 private:
  struct Request {
    const std::vector<pack::Chart>* charts = nullptr;
    pack::PackOptions options;
    pack::PackResult result;
    std::exception_ptr error;
    bool done = false;
  };
  std::size_t maxBatch_;
  std::chrono::microseconds linger_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Request*> pending_;
  bool leading_ = false;
  PackQueueStats stats_;
};

/// Whether two option sets pack alike (every field that reaches packChartSets).
bool samePackOptions(const pack::PackOptions& a, const pack::PackOptions& b);

}  // namespace citylod
